"""Sub-commands of floor 3: ``smooth``, ``track`` and ``compare`` (thin shells over the library).

gtsam, filterpy and matplotlib are imported inside the handlers, so ``satfuse --help``
stays fast.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sequences.errors import ConfigError


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drive", type=Path, required=True, help="drive folder (KITTI raw layout)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--config", default="default", help="fusion preset (configs/fusion) or YAML")
    p.add_argument("--sidecars", type=Path, default=None,
                   help="folder holding gps.csv / odometry.csv / crossview.csv (default: the drive)")  # fmt: skip
    p.add_argument("--gps", type=Path, default=None, help="gps.csv (overrides --sidecars)")
    p.add_argument(
        "--odometry", type=Path, default=None, help="odometry.csv (overrides --sidecars)"
    )
    p.add_argument("--vo", type=Path, default=None,
                   help="visual-odometry poses (KITTI format; row k pairs with frame k) instead of odometry.csv")  # fmt: skip
    p.add_argument(
        "--crossview", type=Path, default=None, help="crossview.csv (overrides --sidecars)"
    )
    p.add_argument("--no-gps", action="store_true", help="leave GPS out")
    p.add_argument("--no-crossview", action="store_true", help="leave cross-view out")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("smooth", help="offline batch smoothing of a drive (Levenberg-Marquardt)")
    _common(p)
    p.set_defaults(func=cmd_smooth)

    p = sub.add_parser("track", help="online iSAM2 tracking, frame by frame")
    _common(p)
    p.add_argument(
        "--fixed-lag", type=float, default=None, help="fixed-lag smoother, lag in seconds"
    )
    p.add_argument("--latency-frames", type=int, default=None,
                   help="cross-view results arrive this many frames late")  # fmt: skip
    p.add_argument("--frontend", choices=("crossview", "network"), default="crossview",
                   help="cross-view results from crossview.csv (default), or from the network "
                   "run in the loop on patches centred by iSAM2's prediction")  # fmt: skip
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="network checkpoint for --frontend network (default checkpoints/cpu-small.pt)")  # fmt: skip
    p.add_argument("--refine", type=Path, default=None, metavar="CKPT",
                   help="--frontend network: a refinement stage after the checkpoint")  # fmt: skip
    p.add_argument("--tta", default="none", choices=["none", "mirror"],
                   help="--frontend network: 'mirror' averages each frame with its mirror image")  # fmt: skip
    p.add_argument("--threads", type=int, default=None, help="torch threads (--frontend network)")
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("compare", help="every method side by side: metrics.json, report.md, plots")
    _common(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("crossview-stats",
                       help="a front end's errors against the truth: the figures a fusion preset takes")  # fmt: skip
    p.add_argument("--drive", type=Path, nargs="+", required=True,
                   help="drive folder(s) with ground truth; several are pooled")  # fmt: skip
    p.add_argument("--config", default="network", help="fusion preset (configs/fusion) or YAML")
    p.add_argument("--sidecars", type=Path, nargs="+", default=None,
                   help="sidecar folder per drive (default: each drive)")  # fmt: skip
    p.add_argument("--crossview", type=Path, nargs="+", default=None,
                   help="crossview.csv per drive (overrides --sidecars)")  # fmt: skip
    p.add_argument("--inlier-m", type=float, default=5.0,
                   help="rows within this distance of the truth feed the correlation times")  # fmt: skip
    p.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    p.set_defaults(func=cmd_crossview_stats)


def _load(args, use_crossview: bool = True):
    from .config import load_fusion_config
    from .inputs import load_measurements

    cfg = load_fusion_config(args.config)
    m = load_measurements(
        args.drive, cfg, sidecar_dir=args.sidecars, gps=args.gps, odometry=args.odometry,
        vo=args.vo, crossview=args.crossview, use_gps=not args.no_gps,
        use_crossview=use_crossview and not args.no_crossview,
    )  # fmt: skip
    for line in m.drops.lines():
        print(f"left out / reported: {line}")
    return cfg, m


def _write_drops(out: Path, m) -> None:
    from sequences.io import atomic_write

    with atomic_write(out / "inputs.json") as f:
        json.dump({"drive": m.name, "frames": m.n_frames, "gps_fixes": int(m.gps_t.size),
                   "crossview_rows": int(m.cv_frame.size), "dropped": m.drops.as_dict()}, f, indent=2)  # fmt: skip


def cmd_smooth(args) -> int:
    import numpy as np

    from sequences.tum import write_tum

    from .metrics import build_metrics, write_metrics
    from .smoother import smooth

    cfg, m = _load(args)
    args.out.mkdir(parents=True, exist_ok=True)
    r = smooth(m, cfg)
    write_tum(args.out / "fused_batch.tum", m.t_s, r.poses, m.datum)
    np.save(args.out / "fused_batch_cov_body.npy", r.cov_body)
    _write_drops(args.out, m)
    print(f"smoothed {m.n_frames} frames in {r.optimize_s:.2f} s ({r.iterations} iterations), "
          f"marginals {r.marginals_s:.2f} s -> {args.out / 'fused_batch.tum'}")  # fmt: skip
    if m.truth is not None:
        met = build_metrics(m.name, m.truth, {"fused_batch": (r.poses, r.cov_xy_world())},
                            np.zeros(0), r.optimize_s, m.datum)  # fmt: skip
        write_metrics(args.out / "metrics.json", met)
        pe = met["methods"]["fused_batch"]["position_error_m"]
        print(f"fused_batch position error: median {pe['median']:.2f} m, mean {pe['mean']:.2f} m")
    return 0


def cmd_track(args) -> int:
    import numpy as np

    from sequences.tum import write_tum

    from .metrics import build_metrics, write_metrics
    from .tracker import replay

    if args.frontend == "network":
        return _track_network(args)
    if args.checkpoint is not None or args.refine is not None or args.tta != "none":
        raise ConfigError("--checkpoint, --refine and --tta are for --frontend network (the "
                          "network in the loop)")  # fmt: skip
    cfg, m = _load(args)
    args.out.mkdir(parents=True, exist_ok=True)
    tr = replay(m, cfg, latency_frames=args.latency_frames, fixed_lag_s=args.fixed_lag)
    write_tum(args.out / "fused_isam2.tum", m.t_s, tr.filter_poses, m.datum)
    ok = np.isfinite(tr.final_poses).all(axis=1)
    write_tum(args.out / "fused_isam2_final.tum", m.t_s[ok], tr.final_poses[ok], m.datum)
    _write_drops(args.out, m)
    for line in tr.drops.lines():
        print(f"tracker left out: {line}")
    p50, p99 = np.percentile(tr.step_ms, [50, 99])
    print(f"tracked {m.n_frames} frames: update p50 {p50:.2f} ms, p99 {p99:.2f} ms "
          f"-> {args.out / 'fused_isam2.tum'}")  # fmt: skip
    if m.truth is not None:
        met = build_metrics(m.name, m.truth, {"fused_isam2": (tr.filter_poses, tr.filter_cov_xy)},
                            tr.step_ms, float("nan"), m.datum)  # fmt: skip
        write_metrics(args.out / "metrics.json", met)
        pe = met["methods"]["fused_isam2"]["position_error_m"]
        print(f"fused_isam2 (filtering) position error: median {pe['median']:.2f} m")
    return 0


def _track_network(args) -> int:
    """``satfuse track --frontend network``: the tracking loop, the network run on patches
    centred by iSAM2's prediction of each frame. Same outputs as ``track``, plus the
    network's rows (crossview_network.csv) and the frames it declined (declined.json)."""
    import numpy as np

    from sequences.io import atomic_write
    from sequences.sidecars import crossview_rows_from_enu, write_crossview_csv
    from sequences.tum import write_tum

    from .endtoend import DEFAULT_CHECKPOINT
    from .frontend import declined_lines, track_with_network
    from .metrics import build_metrics, write_metrics

    if args.fixed_lag is not None or args.latency_frames is not None:
        raise ConfigError("--fixed-lag and --latency-frames apply to --frontend crossview only")
    if args.crossview is not None:
        raise ConfigError("--crossview is read by --frontend crossview only: the network makes "
                          "the cross-view results in the loop")  # fmt: skip
    ckpt = args.checkpoint or DEFAULT_CHECKPOINT
    cfg, m = _load(args, use_crossview=False)
    r = track_with_network(args.drive, ckpt, config=args.config, threads=args.threads,
                           measurements=m, progress=True, refine=args.refine,
                           tta=args.tta)  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    write_tum(args.out / "fused_isam2.tum", m.t_s, r.filter_poses, m.datum)
    ok = np.isfinite(r.final_poses).all(axis=1)
    write_tum(args.out / "fused_isam2_final.tum", m.t_s[ok], r.final_poses[ok], m.datum)
    write_crossview_csv(args.out / "crossview_network.csv", crossview_rows_from_enu(
        m.t_s[r.cv_frame], r.cv_pose, r.cv_cov, r.cv_score, m.datum))  # fmt: skip
    with atomic_write(args.out / "declined.json") as f:
        json.dump({"checkpoint": str(ckpt), "frames": m.n_frames,
                   "localized": int(r.cv_frame.size),
                   "declined": [[int(i), why] for i, why in r.declined]}, f, indent=2)  # fmt: skip
    _write_drops(args.out, m)
    for line in r.drops.lines():
        print(f"tracker left out: {line}")
    p50, p99 = np.percentile(r.step_ms, [50, 99])
    net = r.network_ms[np.isfinite(r.network_ms)]
    print(f"tracked {m.n_frames} frames with the network in the loop: {r.cv_frame.size} results "
          f"taken, {len(r.declined)} frames declined; network "
          f"{np.median(net) if net.size else float('nan'):.0f} ms p50, update p50 {p50:.2f} ms, "
          f"p99 {p99:.2f} ms -> {args.out / 'fused_isam2.tum'}")  # fmt: skip
    for line in declined_lines(r.declined):
        print(f"declined: {line}")
    if m.truth is not None:
        met = build_metrics(m.name, m.truth, {"fused_isam2": (r.filter_poses, r.filter_cov_xy)},
                            r.step_ms, float("nan"), m.datum)  # fmt: skip
        write_metrics(args.out / "metrics.json", met)
        pe = met["methods"]["fused_isam2"]["position_error_m"]
        print(
            f"fused_isam2 (filtering, network in the loop) position error: median {pe['median']:.2f} m"
        )
    return 0


def cmd_compare(args) -> int:
    from .compare import compare_methods, comparison_metrics, write_tum_files
    from .metrics import write_metrics
    from .report import method_table, write_report

    cfg, m = _load(args)
    args.out.mkdir(parents=True, exist_ok=True)
    comp = compare_methods(m, cfg, progress=True)
    met = comparison_metrics(m, comp)
    write_metrics(args.out / "metrics.json", met)
    write_tum_files(args.out, m, comp)
    _write_drops(args.out, m)
    report = write_report(args.out, m, comp, met)
    for line in method_table(met["methods"]):
        print(line)
    print(f"-> {args.out / 'metrics.json'}, {report}")
    return 0


def cmd_crossview_stats(args) -> int:
    """``satfuse crossview-stats``: measure the front end behind crossview.csv files on
    drives with ground truth; prints (and with ``--out`` writes) the JSON of
    :func:`fusion.metrics.crossview_error_stats`, pooled, with a line per drive. The claimed
    covariances are read as the graph takes them, i.e. with the preset's ``cov_scale``
    applied: a preset's new ``cov_scale`` is its present one times ``core_variance_scale``."""
    from sequences.io import atomic_write

    from .config import load_fusion_config
    from .inputs import load_measurements
    from .metrics import crossview_error_stats

    if not args.inlier_m > 0:
        raise ConfigError(f"--inlier-m must be positive, got {args.inlier_m}")
    n = len(args.drive)
    for flag, vals in (("--sidecars", args.sidecars), ("--crossview", args.crossview)):
        if vals is not None and len(vals) != n:
            raise ConfigError(f"{flag} takes one path per --drive ({n}), got {len(vals)}")
    cfg = load_fusion_config(args.config)
    drives, per_drive = [], []
    for k, drive in enumerate(args.drive):
        m = load_measurements(drive, cfg, use_gps=False,
                              sidecar_dir=args.sidecars[k] if args.sidecars else None,
                              crossview=args.crossview[k] if args.crossview else None)  # fmt: skip
        if m.truth is None:
            raise ConfigError(f"{drive}: the drive has no ground truth to measure against")
        if m.cv_frame.size == 0:
            raise ConfigError(f"{drive}: no cross-view rows (make crossview.csv with "
                              "`satfuse localize` or `satfuse sensors --crossview PRESET`)")  # fmt: skip
        rows = (m.t_s, m.truth, m.cv_frame, m.cv_pose, m.cv_cov)
        drives.append(rows)
        one = crossview_error_stats([rows], inlier_m=args.inlier_m)
        per_drive.append({"drive": m.name, "rows": one["rows"],
                          "median_m": one["position_error_m"]["median"],
                          "core_variance_scale": one["core_variance_scale"]})  # fmt: skip
    stats = {"config": args.config, "config_cov_scale": cfg.crossview.cov_scale,
             **crossview_error_stats(drives, inlier_m=args.inlier_m),
             "per_drive": per_drive}  # fmt: skip
    text = json.dumps(stats, indent=2)
    print(text)
    if args.out is not None:
        with atomic_write(args.out) as f:
            f.write(text + "\n")
    return 0
