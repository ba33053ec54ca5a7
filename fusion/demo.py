"""``satfuse demo``, the embedded default end to end, as a library.

The demo is a synthetic town and drive (cached after the first
run), simulated consumer GPS and wheel odometry, the shipped checkpoint as the cross-view
front end, then batch smoothing, iSAM2 tracking, the baselines and the network tracking
loop, compared in one report. Every stage writes atomically and its products are cached
under a key of everything they depend on, so an interrupted demo picks up where it was.

The stages that need gtsam, torch or OpenCV import them where they run, so that importing
this module (``satfuse --help`` reads :data:`DEFAULT_CHECKPOINT`) stays cheap.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from sequences.commands import write_sensor_sidecars
from sequences.config import StrictModel, load_config
from sequences.errors import ConfigError, InputError
from sequences.io import atomic_write
from sequences.kitti_raw import open_drive
from sequences.satmap import read_georef
from sequences.sidecars import read_crossview_csv
from sequences.synth.config import load_simulate_config

from .config import load_fusion_config
from .inputs import OFFLINE_CROSSVIEW_CSV, load_measurements
from .metrics import build_metrics, write_metrics
from .noise_fit import check_provenance, file_sha256

REPO = Path(__file__).resolve().parent.parent
DEFAULT_CHECKPOINT = REPO / "checkpoints" / "cpu-small.pt"


class DemoConfig(StrictModel):
    """``configs/demo/*.yaml``: what the embedded default runs."""

    seed: int = 0
    frames: int = Field(600, gt=1)
    town: str = "urban"  # configs/synth preset
    town_size_m: float = Field(700.0, gt=0)
    # How far a patch's prior may lie from the true pose (GPS error, the tracking loop's
    # prediction error): the drive keeps the patch's half-diagonal plus this inside the map.
    prior_slack_m: float = Field(15.0, ge=0)
    town_seed_tries: int = Field(50, gt=0)
    camera_width_px: int = Field(512, gt=0)
    camera_height_px: int = Field(160, gt=0)
    gps: str = "consumer"
    odometry: str = "wheel"
    fusion: str = "default"
    checkpoint: str = "checkpoints/cpu-small.pt"
    # A refinement stage run after it (flownet/two_stage.py), or none.
    refine: str | None = None
    # Test-time augmentation of the network: "mirror" averages each frame with its mirror
    # image (flownet/tta.py; twice the network's time).
    tta: Literal["none", "mirror"] = "none"
    batch_size: int = Field(8, gt=0)
    threads: int = Field(2, gt=0)
    tracking_loop: bool = True


def load_demo_config(name_or_path: str = "default") -> DemoConfig:
    return load_config(name_or_path, DemoConfig, kind="demo")


def default_cache_dir() -> Path:
    root = os.environ.get("SATFUSE_CACHE") or os.environ.get("XDG_CACHE_HOME")
    return (Path(root) if root else Path.home() / ".cache") / "satfuse"


def _resolve(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() or p.exists() else REPO / p


def patch_reach_m(checkpoint: Path) -> float:
    """How far the network's satellite patch reaches from its centre (its half-diagonal, the
    patch being turned to any heading), from the checkpoint's model configuration."""
    from flownet.checkpoint import load_checkpoint  # torch

    mc = load_checkpoint(checkpoint)["cfg"].model
    return float((mc.sat_size_px - 1) / 2 * mc.m_per_px * np.sqrt(2.0))


@dataclass(frozen=True)
class _Streets:
    """What ``make_trajectory`` reads of a World (its road graph and seed), so that a town
    seed's route can be tried without rendering the town's rasters."""

    roads: object
    seed: int


def _route_clearance_m(T_w_veh: np.ndarray, size_m: tuple[float, float]) -> float:
    """Least distance from the drive to the edge of its town (= the satellite mosaic, both
    centred on the town's datum)."""
    return float(
        min(
            size_m[0] / 2 - np.abs(T_w_veh[:, 0]).max(), size_m[1] / 2 - np.abs(T_w_veh[:, 1]).max()
        )
    )


def demo_town_seed(sim, first_seed: int, frames: int, clearance_m: float, tries: int) -> int:
    """The first town seed from ``first_seed`` whose drive stays ``clearance_m`` inside the
    town, so that no frame's patch reaches past the mosaic. Streets run to 12 m of a
    synthetic town's edge and a drive is a random walk over them, so a larger town alone does
    not keep a drive inside; trying the routes needs only the road graphs (milliseconds).
    This mirrors ``simulate_drive``'s town (road graph from ``[seed, 2]``) and route
    (``make_trajectory(..., seed=1)``); :func:`demo_drive` checks the rendered drive."""
    from sequences.synth.drive import make_trajectory, start_time_ns  # OpenCV
    from sequences.synth.town import make_road_graph

    best = -np.inf
    for seed in range(first_seed, first_seed + tries):
        roads = make_road_graph(sim.town, np.random.default_rng([seed, 2]))
        traj = make_trajectory(
            _Streets(roads, seed), sim.drive, frames, seed=1, start_ns=start_time_ns(sim.drive)
        )
        c = _route_clearance_m(traj.T_w_veh, sim.town.size_m)
        if c >= clearance_m:
            return seed
        best = max(best, c)
    raise ConfigError(
        f"no town seed in {first_seed}..{first_seed + tries - 1} keeps a {frames}-frame drive "
        f"{clearance_m:.0f} m inside a {sim.town.size_m[0]:.0f} m town (best {best:.0f} m): "
        "use a larger town_size_m or fewer frames"
    )


def demo_drive(
    cfg: DemoConfig, cache: Path, progress: bool = True, checkpoint: Path | None = None
) -> Path:
    """The demo's synthetic town and drive, rendered once and cached (atomic folder).

    The drive keeps the network's patch (``checkpoint``'s, default the demo's) plus
    ``prior_slack_m`` inside the satellite mosaic, so no frame is declined for a patch off
    the map.
    """
    from sequences.synth.simulate import simulate_drive  # OpenCV

    sim = load_simulate_config(cfg.town)
    sim = sim.model_validate(
        {
            **sim.model_dump(),
            "town": {**sim.town.model_dump(), "size_m": (cfg.town_size_m, cfg.town_size_m)},
            "camera": {
                **sim.camera.model_dump(),
                "width_px": cfg.camera_width_px,
                "height_px": cfg.camera_height_px,
            },
        }
    )
    clearance_m = round(
        patch_reach_m(checkpoint or _resolve(cfg.checkpoint)) + cfg.prior_slack_m, 1
    )
    key = hashlib.sha256(
        json.dumps(
            [sim.model_dump(mode="json"), cfg.seed, cfg.frames, clearance_m], sort_keys=True
        ).encode()
    ).hexdigest()[:12]
    root = cache / f"drive-{key}"
    found = sorted(root.glob("*/*_drive_*_sync"))
    if found and (found[0] / "oxts" / "timestamps.txt").is_file():
        return found[0]
    seed = demo_town_seed(sim, cfg.seed, cfg.frames, clearance_m, cfg.town_seed_tries)
    path = simulate_drive(root, sim, seed, cfg.frames, show_progress=progress)
    # The check on the written drive: its truth in the mosaic's ENU (the town's datum).
    town_datum = read_georef(path / "satellite" / "mosaic.json").datum
    got = _route_clearance_m(open_drive(path).poses_enu(town_datum), sim.town.size_m)
    if got < clearance_m - 0.5:
        raise ConfigError(
            f"{path}: the rendered drive comes {got:.1f} m from the town's edge, "
            f"not the {clearance_m:.1f} m its route promised (demo_town_seed and simulate_drive disagree)"
        )
    return path


def demo_sensors(cfg: DemoConfig, drive_path: Path, side: Path) -> None:
    """GPS and odometry sidecars of the demo drive (deterministic under the seed)."""
    if (side / "gps.csv").is_file() and (side / "odometry.csv").is_file():
        return
    write_sensor_sidecars(
        drive_path, cfg.gps, cfg.odometry, seed=cfg.seed, out=side, log=lambda line: None
    )


def run_demo(
    out: Path, cfg: DemoConfig, cache: Path, progress: bool = True, log=print, device: str = "auto"
) -> dict:
    """The embedded default end to end; returns a summary dict (also written as demo.json).
    ``device``: where the network runs (auto | cpu | cuda[:N], flownet/device.py)."""
    from flownet.device import resolve_device  # torch

    from .compare import compare_methods, comparison_metrics, write_tum_files  # gtsam
    from .frontend import LOCALIZE_REVISION, NetworkOptions, localize  # torch
    from .network_track import track_with_network  # torch, gtsam
    from .report import method_table, write_report  # gtsam, matplotlib

    t_start = time.perf_counter()
    on = resolve_device(device)
    ckpt = _resolve(cfg.checkpoint)
    fine = _resolve(cfg.refine) if cfg.refine else None
    for path in (ckpt, fine):
        if path is not None and not path.is_file():
            raise InputError(path, "checkpoint does not exist (train one: see docs/flownet.md)")
    out.mkdir(parents=True, exist_ok=True)
    cache.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    t = time.perf_counter()
    drive = demo_drive(cfg, cache, progress, checkpoint=ckpt)
    timings["drive_s"] = time.perf_counter() - t
    log(f"[1/5] synthetic drive   {drive}  ({timings['drive_s']:.1f} s)")

    side = drive.parent.parent / f"sidecars-{cfg.gps}-{cfg.odometry}-{cfg.seed}"
    demo_sensors(cfg, drive, side)
    log(f"[2/5] sensors           {cfg.gps} GPS, {cfg.odometry} odometry -> {side}")

    t = time.perf_counter()
    key = file_sha256(ckpt)[:12] + (f"-{file_sha256(fine)[:12]}" if fine else "")
    key += "-mirror" if cfg.tta == "mirror" else ""
    key += f"-v{LOCALIZE_REVISION}"  # what localize does besides the network (its priors)
    key += "" if on.type == "cpu" else f"-{on.type}"  # a GPU's float sums differ in the last bits
    cv_cache = side / f"crossview-{key}.csv"
    network = NetworkOptions(threads=cfg.threads, refine=fine, tta=cfg.tta, device=on)
    if not cv_cache.is_file():
        res = localize(
            drive,
            ckpt,
            cv_cache,
            sidecar_dir=side,
            batch_size=cfg.batch_size,
            progress=progress,
            network=network,
        )
        declined = res.declined
        with atomic_write(cv_cache.with_suffix(".declined.json")) as f:
            json.dump(
                {
                    "declined": declined,
                    "prior": res.prior_description,
                    "seconds": res.seconds,
                    "frames": res.frames,
                },
                f,
            )
    meta = json.loads(cv_cache.with_suffix(".declined.json").read_text())
    # The offline methods' rows: query headings from the whole drive's GPS/odometry
    # smoother, so the first seconds, declined above for want of a heading, have rows too.
    cv_offline_cache = side / f"crossview_offline-{key}.csv"
    if not cv_offline_cache.is_file():
        localize(
            drive,
            ckpt,
            cv_offline_cache,
            sidecar_dir=side,
            batch_size=cfg.batch_size,
            progress=progress,
            network=network,
            prior_heading="smoothed",
        )
    timings["localize_s"] = time.perf_counter() - t
    fps = meta["frames"] / meta["seconds"] if meta["seconds"] > 0 else float("nan")
    log(
        f"[3/5] localize          {meta['frames'] - len(meta['declined'])} frames localized, "
        f"{len(meta['declined'])} declined, {fps:.1f} frames/s (prior: {meta['prior']}); "
        f"{len(read_crossview_csv(cv_offline_cache))} rows for the offline methods "
        "(smoothed heading)"
    )

    # The run's own copy of its inputs, so the report folder is self-contained.
    run_side = out / "sidecars"
    run_side.mkdir(exist_ok=True)
    for name in ("gps.csv", "odometry.csv"):
        shutil.copyfile(side / name, run_side / name)
    shutil.copyfile(cv_cache, run_side / "crossview.csv")
    shutil.copyfile(cv_offline_cache, run_side / OFFLINE_CROSSVIEW_CSV)

    t = time.perf_counter()
    fcfg = load_fusion_config(cfg.fusion)
    warning = check_provenance(fcfg, cfg.fusion, ckpt)
    if warning:
        log(f"warning: {warning}")
    m = load_measurements(drive, fcfg, sidecar_dir=run_side)
    m_off = load_measurements(
        drive, fcfg, sidecar_dir=run_side, crossview=run_side / OFFLINE_CROSSVIEW_CSV
    )
    comp = compare_methods(m, fcfg, progress=progress, offline=m_off)
    metrics = comparison_metrics(m, comp)
    timings["fusion_s"] = time.perf_counter() - t
    log(f"[4/5] fusion            batch, iSAM2, EKF and baselines ({timings['fusion_s']:.1f} s)")

    loop_rows: dict[str, dict] = {}
    loop_summary = None
    if cfg.tracking_loop:
        t = time.perf_counter()
        lr = track_with_network(
            drive,
            ckpt,
            sidecar_dir=run_side,
            config=cfg.fusion,
            progress=progress,
            network=network,
        )
        timings["tracking_loop_s"] = time.perf_counter() - t
        loop_methods = {"tracking_loop": (lr.filter_poses, lr.filter_cov)}
        for lag in sorted(lr.lag_poses):
            loop_methods[f"tracking_loop_lag{lag:g}s"] = (lr.lag_poses[lag], lr.lag_cov[lag])
        lm = build_metrics(m.name, m.truth, loop_methods, lr.step_ms, float("nan"), m.datum)
        loop_rows["tracking_loop (isam2)"] = lm["methods"]["tracking_loop"]
        for name in loop_methods:
            if name != "tracking_loop":
                loop_rows[name] = lm["methods"][name]
        loop_summary = {
            "metrics": lm["methods"]["tracking_loop"],
            "lag_metrics": {k: v for k, v in lm["methods"].items() if k != "tracking_loop"},
            "declined": len(lr.declined),
            "network_ms_p50": float(np.nanmedian(lr.network_ms)),
            "prior_sigma_m_median": float(np.median(lr.prior_sigma_m)),
            "prior_error_m_median": float(
                np.median(np.linalg.norm(lr.priors[:, :2] - m.truth[:, :2], axis=1))
            ),
        }
        with atomic_write(out / "tracking_loop.json") as f:
            json.dump(loop_summary, f, indent=2)
        log(
            f"[5/5] tracking loop     patches centred by iSAM2's prediction ({timings['tracking_loop_s']:.1f} s)"
        )
    write_metrics(out / "metrics.json", metrics)
    write_tum_files(out, m, comp)
    report = write_report(out, m, comp, metrics)
    _append_demo_section(report, cfg, meta, loop_summary, metrics, timings)
    timings["total_s"] = time.perf_counter() - t_start
    table = method_table({**metrics["methods"], **loop_rows})
    summary = {"out": str(out), "drive": str(drive), "timings_s": timings, "table": table}
    with atomic_write(out / "demo.json") as f:
        json.dump(summary, f, indent=2)
    log("")
    for line in table:
        log(line)
    log("")
    log(f"report: {report}  ({timings['total_s']:.0f} s in all)")
    return summary


def _append_demo_section(
    report: Path, cfg: DemoConfig, meta: dict, loop: dict | None, metrics: dict, timings: dict
) -> None:
    text = report.read_text()
    lines = [
        "",
        "## The demo's front end",
        "",
        f"Cross-view poses come from the shipped network ({cfg.checkpoint}) run on every frame "
        f"with patches cut around: {meta['prior']}. {len(meta['declined'])} of {meta['frames']} "
        "frames were declined (listed in the cache's .declined.json).",
    ]
    if loop is not None:
        gps_c = metrics["methods"].get("fused_isam2", {}).get("position_error_m", {})
        lines += [
            "",
            "## Tracking loop vs GPS-centred patches",
            "",
            "| patches centred by | fused iSAM2 (filtering) median m | mean m |",
            "|---|---|---|",
            f"| GPS fix + heading prior | {gps_c.get('median', float('nan')):.2f} | {gps_c.get('mean', float('nan')):.2f} |",
            f"| iSAM2 prediction (tracking loop) | {loop['metrics']['position_error_m']['median']:.2f} "
            f"| {loop['metrics']['position_error_m']['mean']:.2f} |",
            "",
            f"In the loop the prior handed to the network was {loop['prior_error_m_median']:.2f} m "
            f"from the truth (median), with a 1-sigma claim of {loop['prior_sigma_m_median']:.2f} m.",
        ]
    lines += ["", "Stage times: " + ", ".join(f"{k} {v:.1f}" for k, v in timings.items())]
    with atomic_write(report) as f:
        f.write(text + "\n".join(lines) + "\n")
