"""What ``satfuse smooth``, ``track``, ``compare``, ``crossview-stats`` and ``fit-noise`` do, as
library functions.

Each takes plain values (a drive's inputs as :class:`DriveInputs`), writes its outputs, reports
through ``log`` and returns the warnings its fusion preset drew (which the command line prints
after its own output). The argument parsing is ``fusion.cli.fusion``. gtsam, the network and
matplotlib are imported where they run, so that importing this module stays cheap.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sequences.errors import ConfigError, InputError
from sequences.io import atomic_write
from sequences.sidecars import crossview_rows_from_enu, write_crossview_csv

from .config import load_fusion_config
from .inputs import load_measurements, offline_crossview_file
from .metrics import build_metrics, crossview_error_stats, lag_method_name, write_metrics
from .noise_fit import DriveSource, check_provenance, fit_noise, summary_lines, write_preset
from .outputs import write_method_files

Log = Callable[[str], None]


@dataclass(frozen=True)
class DriveInputs:
    """One drive and the sensor files fused on it; ``sidecars`` is the folder of gps.csv /
    odometry.csv / crossview.csv (default: the drive), the single files override it."""

    drive: Path
    config: str = "default"  # fusion preset (configs/fusion) or YAML
    sidecars: Path | None = None
    gps: Path | None = None
    odometry: Path | None = None
    vo: Path | None = None  # visual-odometry poses (KITTI format) instead of odometry.csv
    crossview: Path | None = None
    use_gps: bool = True
    use_crossview: bool = True


def offline_inputs(inputs: DriveInputs) -> DriveInputs | None:
    """The inputs of the offline methods where they differ: the sidecar folder's
    crossview_offline.csv (:data:`fusion.inputs.OFFLINE_CROSSVIEW_CSV`) in place of
    crossview.csv, unless a cross-view file is named or cross-view is left out."""
    if inputs.crossview is not None or not inputs.use_crossview:
        return None
    path = offline_crossview_file(inputs.drive, inputs.sidecars)
    return None if path is None else replace(inputs, crossview=path)


def measurements_of(inputs: DriveInputs, cfg, use_crossview: bool = True):
    """The drive's :class:`fusion.inputs.Measurements` under an already loaded preset."""
    return load_measurements(
        inputs.drive,
        cfg,
        sidecar_dir=inputs.sidecars,
        gps=inputs.gps,
        odometry=inputs.odometry,
        vo=inputs.vo,
        crossview=inputs.crossview,
        use_gps=inputs.use_gps,
        use_crossview=use_crossview and inputs.use_crossview,
    )


def load_drive(
    inputs: DriveInputs,
    use_crossview: bool = True,
    checkpoint: Path | None = None,
    log: Log = print,
):
    """``(fusion config, Measurements, warnings)``; the rows left out are logged."""
    cfg = load_fusion_config(inputs.config)
    warning = check_provenance(cfg, inputs.config, checkpoint)
    m = measurements_of(inputs, cfg, use_crossview)
    for line in m.drops.lines():
        log(f"left out / reported: {line}")
    return cfg, m, [warning] if warning else []


def _write_drops(out: Path, m) -> None:
    with atomic_write(out / "inputs.json") as f:
        json.dump(
            {
                "drive": m.name,
                "frames": m.n_frames,
                "gps_fixes": int(m.gps_t.size),
                "crossview_rows": int(m.cv_frame.size),
                "dropped": m.drops.as_dict(),
            },
            f,
            indent=2,
        )


def smooth_drive(inputs: DriveInputs, out: Path, log: Log = print) -> list[str]:
    """Offline batch smoothing: ``fused_batch.tum`` (+ covariances), inputs.json and, with
    ground truth, metrics.json (without, selfcheck.json). Returns the preset's warnings."""
    from .smoother import smooth  # gtsam

    offline = offline_inputs(inputs)
    if offline is not None:
        log(f"cross-view rows for offline smoothing: {offline.crossview}")
    cfg, m, warnings = load_drive(offline or inputs, log=log)
    out.mkdir(parents=True, exist_ok=True)
    r = smooth(m, cfg)
    write_method_files(
        out, m.t_s, {"fused_batch": r.poses}, {"fused_batch": r.cov_world()}, m.datum
    )
    _write_drops(out, m)
    log(
        f"smoothed {m.n_frames} frames in {r.optimize_s:.2f} s ({r.iterations} iterations), "
        f"marginals {r.marginals_s:.2f} s -> {out / 'fused_batch.tum'}"
    )
    if "crossview_adapt" in r.info:
        from .report import adapt_line

        log("cross-view noise level: " + adapt_line(r.info["crossview_adapt"]))
    if m.truth is not None:
        met = build_metrics(
            m.name,
            m.truth,
            {"fused_batch": (r.poses, r.cov_world())},
            np.zeros(0),
            r.optimize_s,
            m.datum,
        )
        write_metrics(out / "metrics.json", met)
        pe = met["methods"]["fused_batch"]["position_error_m"]
        log(f"fused_batch position error: median {pe['median']:.2f} m, mean {pe['mean']:.2f} m")
    else:
        _selfcheck(out, m, {"fused_batch": (r.poses, r.cov_world())}, cfg, log)
    return warnings


def _selfcheck(out: Path, m, methods: dict, cfg, log: Log) -> dict:
    """A drive without ground truth: selfcheck.json (the methods against the drive's own
    GPS and odometry, :mod:`fusion.selfcheck`) instead of metrics.json, and its table."""
    from .selfcheck import build_selfcheck, log_selfcheck, write_selfcheck  # gtsam

    sc = build_selfcheck(m, methods, cfg)
    log_selfcheck(sc, log)
    log(f"-> {write_selfcheck(out, sc)}")
    return sc


def track_drive(
    inputs: DriveInputs,
    out: Path,
    fixed_lag_s: float | None = None,
    latency_frames: int | None = None,
    lags_s: list[float] | None = None,
    log: Log = print,
) -> list[str]:
    """Online iSAM2 tracking of crossview.csv's results, frame by frame: the filtered
    estimate, each fixed lag (``lags_s``, default the preset's) and the end-of-drive
    trajectory. Returns the preset's warnings."""
    from .replay import replay  # gtsam

    cfg, m, warnings = load_drive(inputs, log=log)
    out.mkdir(parents=True, exist_ok=True)
    tr = replay(
        m, cfg, latency_frames=latency_frames, fixed_lag_s=fixed_lag_s, output_lags_s=lags_s
    )
    methods = _write_online(out, m, tr)
    _write_drops(out, m)
    for line in tr.drops.lines():
        log(f"tracker left out: {line}")
    p50, p99 = np.percentile(tr.step_ms, [50, 99])
    log(
        f"tracked {m.n_frames} frames: update p50 {p50:.2f} ms, p99 {p99:.2f} ms "
        f"-> {out / 'fused_isam2.tum'}"
    )
    if m.truth is not None:
        met = build_metrics(m.name, m.truth, methods, tr.step_ms, float("nan"), m.datum)
        write_metrics(out / "metrics.json", met)
        _log_online(met, log)
    else:
        _selfcheck(out, m, methods, cfg, log)
    return warnings


def _write_online(out: Path, m, r) -> dict:
    """The online outputs of a track (``TrackResult`` or the network loop's result): the
    filtered estimate, each fixed lag and the end-of-drive trajectory, each a TUM file
    with its covariance beside it. Returns them as ``build_metrics`` takes them."""
    methods = {"fused_isam2": (r.filter_poses, r.filter_cov)}
    for lag in sorted(r.lag_poses):
        methods[lag_method_name(lag)] = (r.lag_poses[lag], r.lag_cov[lag])
    methods["fused_isam2_final"] = (r.final_poses, r.final_cov)
    write_method_files(
        out,
        m.t_s,
        {k: v[0] for k, v in methods.items()},
        {k: v[1] for k, v in methods.items()},
        m.datum,
    )
    return methods


def _log_online(met: dict, log: Log) -> None:
    for name, v in met["methods"].items():
        pe, cons = v["position_error_m"], v.get("consistency") or {}
        inside = (cons.get("coverage") or {}).get("95")
        log(
            f"{name:22s} position error median {pe['median']:.2f} m"
            + (f", {inside:.0%} inside its 95 % ellipse" if inside is not None else "")
        )


def track_drive_with_network(
    inputs: DriveInputs,
    out: Path,
    checkpoint: Path,
    network=None,
    lags_s: list[float] | None = None,
    log: Log = print,
) -> list[str]:
    """The tracking loop, the network (``checkpoint``) run on patches centred by iSAM2's
    prediction of each frame. Same outputs as :func:`track_drive`, plus the network's rows
    (crossview_network.csv) and the frames it declined (declined.json). Returns the
    preset's warnings."""
    from .frontend import declined_lines  # torch
    from .network_track import track_with_network  # torch and gtsam

    cfg, m, warnings = load_drive(inputs, use_crossview=False, checkpoint=checkpoint, log=log)
    r = track_with_network(
        inputs.drive,
        checkpoint,
        config=inputs.config,
        measurements=m,
        progress=True,
        output_lags_s=lags_s,
        network=network,
    )
    out.mkdir(parents=True, exist_ok=True)
    methods = _write_online(out, m, r)
    write_crossview_csv(
        out / "crossview_network.csv",
        crossview_rows_from_enu(m.t_s[r.cv_frame], r.cv_pose, r.cv_cov, r.cv_score, m.datum),
    )
    with atomic_write(out / "declined.json") as f:
        json.dump(
            {
                "checkpoint": str(checkpoint),
                "frames": m.n_frames,
                "localized": int(r.cv_frame.size),
                "declined": [[int(i), why] for i, why in r.declined],
            },
            f,
            indent=2,
        )
    _write_drops(out, m)
    for line in r.drops.lines():
        log(f"tracker left out: {line}")
    p50, p99 = np.percentile(r.step_ms, [50, 99])
    net = r.network_ms[np.isfinite(r.network_ms)]
    log(
        f"tracked {m.n_frames} frames with the network in the loop: {r.cv_frame.size} results "
        f"taken, {len(r.declined)} frames declined; network "
        f"{np.median(net) if net.size else float('nan'):.0f} ms p50, update p50 {p50:.2f} ms, "
        f"p99 {p99:.2f} ms -> {out / 'fused_isam2.tum'}"
    )
    for line in declined_lines(r.declined):
        log(f"declined: {line}")
    if m.truth is not None:
        met = build_metrics(m.name, m.truth, methods, r.step_ms, float("nan"), m.datum)
        write_metrics(out / "metrics.json", met)
        _log_online(met, log)
    else:
        _selfcheck(out, m, methods, cfg, log)
    return warnings


def compare_drive(
    inputs: DriveInputs,
    out: Path,
    log: Log = print,
    lag_check_every: int | None = None,
    progress: bool = True,
) -> list[str]:
    """Every method side by side: metrics.json (selfcheck.json on a drive without ground
    truth), the TUM files, report.md and its plots (report.md last). With
    ``lag_check_every``, also each online lag's answer beside the batch solve of the data
    so far, at every that many frames (:mod:`fusion.lag_check`; needs ground truth).
    Returns the preset's warnings."""
    from .compare import compare_methods, comparison_metrics, write_tum_files  # gtsam
    from .report import method_table, write_report  # gtsam, matplotlib

    if lag_check_every is not None and lag_check_every < 1:
        raise ConfigError(f"--lag-check takes a frame step of at least 1, got {lag_check_every}")
    cfg, m, warnings = load_drive(inputs, log=log)
    if lag_check_every is not None and m.truth is None:
        raise InputError(inputs.drive, "--lag-check needs ground truth, and the drive has none")
    off = offline_inputs(inputs)
    m_off = None if off is None else measurements_of(off, cfg)
    out.mkdir(parents=True, exist_ok=True)
    comp = compare_methods(
        m, cfg, progress=progress, lag_check_every=lag_check_every, offline=m_off
    )
    if m.truth is None:
        _compare_without_truth(out, m, comp, cfg, log)
        return warnings
    met = comparison_metrics(m, comp)
    write_metrics(out / "metrics.json", met)
    write_tum_files(out, m, comp)
    _write_drops(out, m)
    report = write_report(out, m, comp, met)
    for line in method_table(met["methods"]):
        log(line)
    log(f"-> {out / 'metrics.json'}, {report}")
    return warnings


def _compare_without_truth(out: Path, m, comp, cfg, log: Log) -> None:
    """``compare`` on a drive without ground truth: the TUM and covariance files,
    selfcheck.json and a report.md that says plainly why it has no errors."""
    from .compare import write_tum_files
    from .selfcheck import write_selfcheck_report

    write_tum_files(out, m, comp)
    _write_drops(out, m)
    sc = _selfcheck(out, m, {k: (comp.poses[k], comp.cov.get(k)) for k in comp.poses}, cfg, log)
    log(f"-> {write_selfcheck_report(out, m, comp, sc)}")


def _check_per_drive(n: int, **paths) -> None:
    for flag, vals in paths.items():
        if vals is not None and len(vals) != n:
            raise ConfigError(f"--{flag} takes one path per --drive ({n}), got {len(vals)}")


def crossview_stats(
    drives: list[Path],
    config: str = "network",
    sidecars: list[Path] | None = None,
    crossview: list[Path] | None = None,
    inlier_m: float = 5.0,
) -> dict:
    """The front end behind crossview.csv files measured on drives with ground truth: the
    JSON of :func:`fusion.metrics.crossview_error_stats`, pooled, with a row per drive. The
    claimed covariances are read as the graph takes them, i.e. with the preset's
    ``cov_scale`` applied: a preset's new ``cov_scale`` is its present one times
    ``core_variance_scale``."""
    if not inlier_m > 0:
        raise ConfigError(f"--inlier-m must be positive, got {inlier_m}")
    _check_per_drive(len(drives), sidecars=sidecars, crossview=crossview)
    cfg = load_fusion_config(config)
    pooled, per_drive = [], []
    for k, drive in enumerate(drives):
        m = load_measurements(
            drive,
            cfg,
            use_gps=False,
            sidecar_dir=sidecars[k] if sidecars else None,
            crossview=crossview[k] if crossview else None,
        )
        if m.truth is None:
            raise ConfigError(f"{drive}: the drive has no ground truth to measure against")
        if m.cv_frame.size == 0:
            raise ConfigError(
                f"{drive}: no cross-view rows (make crossview.csv with "
                "`satfuse localize` or `satfuse sensors --crossview PRESET`)"
            )
        rows = (m.t_s, m.truth, m.cv_frame, m.cv_pose, m.cv_cov)
        pooled.append(rows)
        one = crossview_error_stats([rows], inlier_m=inlier_m)
        per_drive.append(
            {
                "drive": m.name,
                "rows": one["rows"],
                "median_m": one["position_error_m"]["median"],
                "core_variance_scale": one["core_variance_scale"],
            }
        )
    return {
        "config": config,
        "config_cov_scale": cfg.crossview.cov_scale,
        **crossview_error_stats(pooled, inlier_m=inlier_m),
        "per_drive": per_drive,
    }


def fit_noise_preset(
    drives: list[Path],
    out: Path,
    base: str = "default",
    name: str | None = None,
    sidecars: list[Path] | None = None,
    crossview: list[Path] | None = None,
    vo: list[Path] | None = None,
    checkpoint: Path | None = None,
    correlation: str = "integrated",
    crossview_offset: bool = False,
    claim_model: str = "power",
    score_power: bool = True,
    adapt: bool = True,
    error_model: str | None = None,
    command: str = "",
    log: Log = print,
) -> Path:
    """Fit the sensor figures of a fusion preset on drives with ground truth
    (:func:`fusion.noise_fit.fit_noise`; ``crossview_offset``: the slowly varying cross-view
    offset too; ``claim_model``: how the covariance follows the claim; ``score_power``: and
    the rows' score; ``adapt``: the batch's covariance at each drive's own noise level;
    ``error_model``: the preset's ``crossview.error_model``, default the base's), log
    them, write the preset ``out`` (named ``name``, default ``out``'s stem) with its
    provenance (``command``: the command line that made it). Nothing is written when an
    input is refused."""
    n = len(drives)
    _check_per_drive(n, sidecars=sidecars, crossview=crossview, vo=vo)
    if out.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"--out must name a .yaml file, got {out}")
    base_cfg = load_fusion_config(base)
    sources = [
        DriveSource(
            d,
            sidecars=sidecars[k] if sidecars else None,
            crossview=crossview[k] if crossview else None,
            vo=vo[k] if vo else None,
        )
        for k, d in enumerate(drives)
    ]
    cfg, figures = fit_noise(
        sources,
        base_cfg,
        name=name or out.stem,
        base_name=base,
        checkpoint=checkpoint,
        correlation=correlation,
        crossview_offset=crossview_offset,
        claim_model=claim_model,
        score_power=score_power,
        adapt=adapt,
        error_model=error_model,
        command=command,
    )
    for line in summary_lines(cfg, figures):
        log(line)
    write_preset(
        out,
        cfg,
        [
            f"Fusion preset '{cfg.name}': its sensor noise models fitted by `satfuse fit-noise` on "
            f"{n} drive(s) with ground truth; every other setting from the preset '{base}'.",
        ],
    )
    log(f"-> {out}")
    return out
