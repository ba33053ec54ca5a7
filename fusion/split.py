"""Every method over the drives of a data set's split, pooled (``satfuse compare-split``).

Each drive is compared as ``satfuse compare`` does, into ``OUT/<drive>/`` (metrics.json,
the TUM and covariance files, report.md). The pooled figures are then computed from those
files, so the covariance that is pooled is the one a user reads back: every method's
frames of every drive in one set, with the same metrics as a single drive's metrics.json,
plus, because a split has few drives and a drive's errors are correlated in time, a
bootstrap over drives (drives drawn with replacement, all of a drawn drive's frames kept)
for an interval of each method's median error and share inside its 95 % ellipse.

A split's drives are the ``DATE/DRIVE`` prefixes of the lines of ``DATASET/<split>.txt``
(what ``satfuse simulate --dataset`` writes), sorted; their sidecars (gps.csv,
odometry.csv, crossview.csv) are ``DATASET/side/<DRIVE>/``, as
``scripts/fusion-sidecars.sh`` makes them. Resumable: a drive whose report.md exists is
not compared again, and ``OUT/split.json`` records the preset the drives were compared
with, so a rerun with another preset is refused instead of mixing the two.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sequences.errors import ConfigError, InputError
from sequences.io import atomic_write

from .metrics import (
    chi2_2dof_threshold,
    method_metrics,
    per_frame_errors,
    position_nees,
    write_metrics,
)

Log = Callable[[str], None]

SPLIT_RECORD = "split.json"
POOLED_JSON = "pooled.json"
POOLED_REPORT = "pooled.md"
#: The file a drive's comparison writes last: its presence marks the drive done.
DONE_FILE = "report.md"
TRUTH_FILE = "ground_truth.tum"


@dataclass(frozen=True)
class SplitDrive:
    name: str
    drive: Path
    sidecars: Path


def split_drives(dataset: Path, split: str, sidecars_root: Path | None = None) -> list[SplitDrive]:
    """The drives of ``DATASET/<split>.txt``, sorted by ``DATE/DRIVE``, each with its
    sidecar folder (``sidecars_root`` or ``DATASET/side``, then the drive's name). A missing
    split file, drive or sidecar folder raises ``InputError`` naming it."""
    dataset = Path(dataset)
    listing = dataset / f"{split}.txt"
    if not listing.is_file():
        have = sorted(p.stem for p in dataset.glob("*.txt")) if dataset.is_dir() else []
        hint = f" (the data set has: {', '.join(have)})" if have else ""
        raise InputError(listing, f"no such split file{hint}")
    rels = set()
    for i, line in enumerate(listing.read_text().splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        parts = s.split("/")
        if len(parts) < 2:
            raise InputError(listing, f"expected DATE/DRIVE/FRAME, got {s!r}", i)
        rels.add((parts[0], parts[1]))
    if not rels:
        raise InputError(listing, "the split lists no frames")
    side_root = Path(sidecars_root) if sidecars_root is not None else dataset / "side"
    out = []
    for date, name in sorted(rels):
        drive = dataset / "raw_data" / date / name
        if not drive.is_dir():
            raise InputError(drive, f"drive of split {split} is missing")
        side = side_root / name
        if not side.is_dir():
            raise InputError(
                side,
                f"no sidecars for drive {name} "
                f"(scripts/fusion-sidecars.sh {dataset} {split} makes them)",
            )
        out.append(SplitDrive(name, drive, side))
    return out


def config_identity(config: str) -> dict:
    """The preset's name and the SHA-256 of its resolved settings."""
    from .config import load_fusion_config

    cfg = load_fusion_config(config)
    sha = hashlib.sha256(cfg.model_dump_json().encode()).hexdigest()
    return {"config": config, "config_sha256": sha}


def _check_record(out: Path, record: dict) -> None:
    path = out / SPLIT_RECORD
    if not path.is_file():
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(path, f"unreadable ({exc}); remove it or use another --out") from None
    for key in ("dataset", "split", "config_sha256"):
        if old.get(key) != record[key]:
            raise InputError(
                path,
                f"{out} holds drives compared with another {key.replace('_sha256', '')} "
                f"({old.get(key)!r}, not {record[key]!r}): use another --out",
            )


def compare_split(
    dataset: Path,
    split: str,
    out: Path,
    config: str = "network",
    sidecars_root: Path | None = None,
    resamples: int = 2000,
    seed: int = 0,
    log: Log = print,
    progress: bool = True,
) -> tuple[dict, list[str]]:
    """Compare every drive of the split (skipping those done), then pool them: writes
    ``OUT/pooled.json`` and ``OUT/pooled.md`` (with calibration.png and per_drive.png) and
    returns ``(pooled, the preset's warnings)``."""
    from tqdm import tqdm

    from .commands import DriveInputs, compare_drive

    if resamples < 0:
        raise ConfigError(f"--resamples must be at least 0, got {resamples}")
    drives = split_drives(dataset, split, sidecars_root)
    out = Path(out)
    record = {"dataset": str(dataset), "split": split, **config_identity(config)}
    _check_record(out, record)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / SPLIT_RECORD) as f:
        json.dump({**record, "drives": [d.name for d in drives]}, f, indent=2)
        f.write("\n")
    warnings: list[str] = []
    with tqdm(drives, desc=f"compare {split}", unit="drive", disable=not progress) as bar:
        for d in bar:
            if (out / d.name / DONE_FILE).is_file():
                continue
            inputs = DriveInputs(d.drive, config=config, sidecars=d.sidecars)
            w = compare_drive(inputs, out / d.name, log=lambda _line: None, progress=False)
            warnings.extend(x for x in w if x not in warnings)
    pooled, nees = pool_folders([out / d.name for d in drives], resamples=resamples, seed=seed)
    pooled = {**record, **pooled}
    write_metrics(out / POOLED_JSON, pooled)
    report = write_pooled_report(out, pooled, nees)
    for line in pooled_lines(pooled):
        log(line)
    log(f"-> {out / POOLED_JSON}, {report}")
    return pooled, warnings


# ----------------------------------------------------------------------------- pooling


def read_drive_folder(
    folder: Path,
) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray | None]]]:
    """A compared drive's truth ``(N, 3)`` and, per method, its poses ``(N, 3)`` (NaN where
    it has none) and world covariance ``(N, 3, 3)`` (None without a covariance file), all
    on the truth's frames, from the files ``compare`` wrote."""
    from sequences.tum import read_tum

    from .outputs import covariance_path, read_method_covariance

    folder = Path(folder)
    t, truth, _ = read_tum(folder / TRUTH_FILE)
    methods: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}
    for tum in sorted(folder.glob("*.tum")):
        if tum.name == TRUTH_FILE:
            continue
        tm, p, _ = read_tum(tum)
        rows = _rows_of(t, tm, tum)
        est = np.full((t.size, 3), np.nan)
        est[rows] = p
        cov = None
        cov_file = covariance_path(tum)
        if cov_file.is_file():
            tc, c = read_method_covariance(cov_file)
            cov = np.full((t.size, 3, 3), np.nan)
            cov[_rows_of(t, tc, cov_file)] = c
        methods[tum.stem] = (est, cov)
    return truth, methods


def _rows_of(t_truth: np.ndarray, t: np.ndarray, path: Path) -> np.ndarray:
    """Index of each time of ``t`` among the truth's times (both written by the same
    writer with 9 decimals, so equal to a nanosecond)."""
    idx = np.clip(np.searchsorted(t_truth, t), 0, max(t_truth.size - 1, 0))
    if t_truth.size == 0 or np.any(np.abs(t_truth[idx] - t) > 1e-6):
        raise InputError(path, "holds times that are not frames of ground_truth.tum beside it")
    return idx


def _online_rows(folder: Path) -> int | None:
    """The cross-view rows the online methods had (``inputs.json`` of a compared drive)."""
    try:
        return int(json.loads((Path(folder) / "inputs.json").read_text())["crossview_rows"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _drive_scores(truth: np.ndarray, est: np.ndarray, cov: np.ndarray | None):
    """Per frame with an estimate: position error (m); and whether the truth is inside the
    95 % ellipse, per frame with a finite covariance (None without one)."""
    err = per_frame_errors(est, truth)["position"]
    if cov is None:
        return err, None
    _, nees = position_nees(est, cov, truth)
    return err, nees <= chi2_2dof_threshold(0.95)


def _interval(values: np.ndarray) -> list[float] | None:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return None
    lo, hi = np.percentile(v, [5.0, 95.0])
    return [round(float(lo), 6), round(float(hi), 6)]


def bootstrap_intervals(
    per_drive: list[tuple[np.ndarray, np.ndarray | None]], resamples: int, seed: int
) -> dict:
    """90 % intervals (5th, 95th percentile over ``resamples`` draws of the drives with
    replacement) of the pooled median error and share inside the 95 % ellipse; a drive
    is ``(errors, inside or None)``."""
    if resamples == 0 or not per_drive:
        return {"median_m": None, "coverage_95": None}
    rng = np.random.default_rng(seed)
    n = len(per_drive)
    medians, shares = np.full(resamples, np.nan), np.full(resamples, np.nan)
    has_cov = any(ins is not None for _, ins in per_drive)
    for b in range(resamples):
        pick = rng.integers(0, n, n)
        e = np.concatenate([per_drive[k][0] for k in pick])
        if e.size:
            medians[b] = np.median(e)
        if has_cov:
            ins = [per_drive[k][1] for k in pick if per_drive[k][1] is not None]
            flags = np.concatenate(ins) if ins else np.zeros(0, bool)
            if flags.size:
                shares[b] = flags.mean()
    return {"median_m": _interval(medians), "coverage_95": _interval(shares) if has_cov else None}


def pool_folders(
    folders: list[Path], resamples: int = 2000, seed: int = 0
) -> tuple[dict, dict[str, np.ndarray]]:
    """The pooled figures of compared drive folders: ``methods`` (each method's metrics over
    every drive's frames, as in a metrics.json, with ``interval_90``), ``per_drive`` (each
    drive's frames, cross-view rows and every method's median and share) and the
    bootstrap's settings; and each method's pooled squared Mahalanobis distances (the
    calibration plot's input; methods with a covariance)."""
    drives = [(Path(f).name, *read_drive_folder(f)) for f in folders]
    # Each drive's per-method errors and 95 % flags, once: the bootstrap and the per-drive
    # rows both read them (a drive without a method's covariance has flags None).
    scored = [
        {name: _drive_scores(tr, e, c) for name, (e, c) in methods.items()}
        for _, tr, methods in drives
    ]
    names: list[str] = []
    for _, _, methods in drives:
        names += [k for k in methods if k not in names]
    pooled_methods, per_drive, nees = {}, [], {}
    for name in names:
        est, truth, cov, scores = [], [], [], []
        any_cov = any(methods.get(name, (None, None))[1] is not None for _, _, methods in drives)
        for (_, tr, methods), drive_scores in zip(drives, scored, strict=True):
            e, c = methods.get(name, (np.full(tr.shape, np.nan), None))
            if c is None and any_cov:
                c = np.full((tr.shape[0], 3, 3), np.nan)
            est.append(e)
            truth.append(tr)
            cov.append(c)
            if np.isfinite(e).all(axis=1).any():
                scores.append(drive_scores[name])
        c_all = np.concatenate(cov) if any_cov else None
        e_all, t_all = np.concatenate(est), np.concatenate(truth)
        entry = method_metrics(e_all, t_all, c_all)
        if c_all is not None:
            nees[name] = position_nees(e_all, c_all, t_all)[1]
        entry["drives"] = len(scores)
        entry["interval_90"] = bootstrap_intervals(scores, resamples, seed)
        pooled_methods[name] = entry
    for folder, (drive, tr, methods), drive_scores in zip(folders, drives, scored, strict=True):
        row = {"drive": drive, "frames": int(tr.shape[0]), "methods": {}}
        cv = methods.get("crossview")
        # The crossview method's rows are the offline methods' (crossview_offline.csv where
        # the drive has one); inputs.json counts those the online methods had.
        row["crossview_rows"] = int(np.isfinite(cv[0]).all(axis=1).sum()) if cv else 0
        row["online_crossview_rows"] = _online_rows(folder)
        for name in methods:
            err, inside = drive_scores[name]
            row["methods"][name] = {
                "median_m": round(float(np.median(err)), 6) if err.size else None,
                "coverage_95": round(float(inside.mean()), 6)
                if inside is not None and inside.size
                else None,
            }
        per_drive.append(row)
    pooled = {
        "drives": len(drives),
        "frames": int(sum(tr.shape[0] for _, tr, _ in drives)),
        "methods": pooled_methods,
        "per_drive": per_drive,
        "bootstrap": {
            "unit": "drive",
            "resamples": int(resamples),
            "seed": int(seed),
            "interval": 0.9,
        },
    }
    return pooled, nees


# ----------------------------------------------------------------------------- report


def _fmt(x, dec: int) -> str:
    return "-" if x is None else f"{x:.{dec}f}"


def _span(iv, dec: int) -> str:
    return "-" if iv is None else f"{iv[0]:.{dec}f}-{iv[1]:.{dec}f}"


def pooled_lines(pooled: dict) -> list[str]:
    """Aligned text: each method's pooled median and share with their drive-bootstrap
    intervals."""
    head = f"{'method':22s} {'frames':>7s} {'median m':>9s} {'90 % interval':>14s} {'cov95':>6s} {'90 % interval':>14s}"
    lines = [
        f"{pooled['drives']} drives of {pooled.get('split', '?')}, {pooled['frames']} frames, pooled",
        head,
        "-" * len(head),
    ]
    for name, v in pooled["methods"].items():
        iv = v["interval_90"]
        frames = v.get("consistency", {}).get("frames", "")
        lines.append(
            f"{name:22s} {frames!s:>7s} {_fmt(v['position_error_m']['median'], 3):>9s} "
            f"{_span(iv['median_m'], 2):>14s} {_fmt(v.get('coverage_95'), 3):>6s} "
            f"{_span(iv['coverage_95'], 2):>14s}"
        )
    return lines


def write_pooled_report(out: Path, pooled: dict, nees: dict[str, np.ndarray]) -> Path:
    """pooled.md: the pooled table with intervals, the consistency table, a row per drive,
    and the pooled calibration plot and the per-drive shares."""
    from .report import consistency_table, method_table

    out = Path(out)
    methods = pooled["methods"]
    lines = [
        f"# {pooled.get('split', 'split')} of {pooled.get('dataset', '?')}: every method, pooled",
        "",
        f"{pooled['drives']} drives, {pooled['frames']} frames, preset `{pooled.get('config')}`. "
        "Each drive's own report is in its folder; the figures below pool every frame of "
        "every drive. The 90 % intervals come from "
        f"{pooled['bootstrap']['resamples']} draws of the drives with replacement (a drive's "
        "frames stay together, since its errors are correlated in time).",
        "",
        "| method | drives | median m | 90 % interval | share in 95 % | 90 % interval |",
        "|---|---|---|---|---|---|",
    ]
    for name, v in methods.items():
        iv = v["interval_90"]
        lines.append(
            f"| {name} | {v['drives']} | {_fmt(v['position_error_m']['median'], 3)} | "
            f"{_span(iv['median_m'], 3)} | {_fmt(v.get('coverage_95'), 3)} | "
            f"{_span(iv['coverage_95'], 3)} |"
        )
    lines += ["", "## Accuracy", "", *method_table(methods, markdown=True)]
    cons = consistency_table(methods)
    if cons:
        lines += ["", "## Consistency", "", *cons]
    shown = [k for k in ("fused_batch", "fused_isam2", "ekf_rts", "gps") if k in methods]
    head = ["drive", "frames", "cross-view rows (online / offline)"] + [
        f"{k} median / share" for k in shown
    ]
    lines += ["", "## Per drive", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in pooled["per_drive"]:
        online = row.get("online_crossview_rows")
        rows = f"{'-' if online is None else online} / {row['crossview_rows']}"
        cells = [row["drive"], str(row["frames"]), rows]
        for k in shown:
            v = row["methods"].get(k)
            cells.append(
                "-" if v is None else f"{_fmt(v['median_m'], 2)} / {_fmt(v['coverage_95'], 2)}"
            )
        lines.append("| " + " | ".join(cells) + " |")
    plots = _pooled_plots(out, pooled, nees)
    if plots:
        lines += ["", "## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots]
    path = out / POOLED_REPORT
    with atomic_write(path) as f:
        f.write("\n".join(lines) + "\n")
    return path


def _pooled_plots(out: Path, pooled: dict, nees: dict[str, np.ndarray]) -> list[Path]:
    from .report import plot_calibration_curves, plot_per_drive_shares

    paths = []
    curves = {k: v for k, v in nees.items() if v.size}
    p = plot_calibration_curves(out / "calibration.png", curves, "pooled: covariance calibration")
    if p is not None:
        paths.append(p)
    paths.append(plot_per_drive_shares(out / "per_drive.png", pooled["per_drive"]))
    return paths
