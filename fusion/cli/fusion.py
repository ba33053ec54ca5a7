"""Fusion commands: ``smooth``, ``track``, ``compare``, ``compare-split``, ``crossview-stats``, ``fit-noise``.

The handlers import :mod:`fusion.commands` when they run (so ``satfuse --help`` stays
fast) and print the warnings their preset drew to stderr after the command's own output,
and not at all when it fails, so that a bad input stays one line.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from sequences.errors import ConfigError

from .maps import add_satellite_args
from .network import add_device_args, add_refine_tta_args, network_options


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drive", type=Path, required=True, help="drive folder (KITTI raw layout)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--config", default="default", help="fusion preset (configs/fusion) or YAML")
    p.add_argument(
        "--sidecars",
        type=Path,
        default=None,
        help="folder holding gps.csv / odometry.csv / crossview.csv, and crossview_offline.csv "
        "for the offline methods where there (default: the drive)",
    )
    p.add_argument("--gps", type=Path, default=None, help="gps.csv (overrides --sidecars)")
    p.add_argument(
        "--odometry", type=Path, default=None, help="odometry.csv (overrides --sidecars)"
    )
    p.add_argument(
        "--vo",
        type=Path,
        default=None,
        help="visual-odometry poses (KITTI format; row k pairs with frame k) instead of odometry.csv",
    )
    p.add_argument(
        "--crossview", type=Path, default=None, help="crossview.csv (overrides --sidecars)"
    )
    p.add_argument("--no-gps", action="store_true", help="leave GPS out")
    p.add_argument("--no-crossview", action="store_true", help="leave cross-view out")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return v


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("smooth", help="offline batch smoothing of a drive (Levenberg-Marquardt)")
    _common(p)
    p.set_defaults(func=cmd_smooth)

    p = sub.add_parser("track", help="online iSAM2 tracking, frame by frame")
    _common(p)
    p.add_argument(
        "--fixed-lag", type=float, default=None, help="fixed-lag smoother, lag in seconds"
    )
    p.add_argument(
        "--latency-frames",
        type=int,
        default=None,
        help="cross-view results arrive this many frames late",
    )
    p.add_argument(
        "--lags",
        type=_positive_float,
        nargs="*",
        default=None,
        metavar="S",
        help="fixed-lag outputs besides the filtered estimate: each frame as known "
        "S seconds later (default: the preset's isam2.output_lags_s, 2 5)",
    )
    p.add_argument(
        "--frontend",
        choices=("crossview", "network"),
        default="crossview",
        help="cross-view results from crossview.csv (default), or from the network "
        "run in the loop on patches centred by iSAM2's prediction",
    )
    p.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="network checkpoint for --frontend network (default checkpoints/cpu-small.pt)",
    )
    add_refine_tta_args(
        p,
        refine_help="--frontend network: a refinement stage after the checkpoint",
        tta_help="--frontend network: 'mirror' averages each frame with its mirror image",
    )
    p.add_argument("--threads", type=int, default=None, help="torch threads (--frontend network)")
    add_device_args(p)  # --frontend network
    add_satellite_args(p, note="; --frontend network")
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("compare", help="every method side by side: metrics.json, report.md, plots")
    _common(p)
    p.add_argument(
        "--export",
        default=None,
        metavar="F",
        help="also write each TUM file of --out (every method, the truth) for map viewers: "
        "geojson, kml, gpx, csv, comma-separated (as `satfuse export` does)",
    )
    p.add_argument(
        "--lag-check",
        type=int,
        default=None,
        metavar="N",
        help="at every N-th frame, also solve the batch of only the data received by each "
        "online lag's time, beside the online answer: whether it is behind the data or "
        "behind the tracker (one batch solve per frame and lag; report.md and "
        "metrics.json's lag_check)",
    )
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser(
        "compare-split",
        help="every method over a data set's split, each drive compared and all pooled, "
        "with drive-bootstrap intervals",
    )
    p.add_argument("dataset", type=Path, help="data set folder (satfuse simulate --dataset)")
    p.add_argument("--split", default="test2", help="split file DATASET/SPLIT.txt (default test2)")
    p.add_argument("--out", type=Path, required=True, help="output folder (resumable)")
    p.add_argument("--config", default="network", help="fusion preset (default network)")
    p.add_argument(
        "--sidecars",
        type=Path,
        default=None,
        help="folder of one sidecar folder per drive (default DATASET/side, as "
        "scripts/fusion-sidecars.sh makes it)",
    )
    p.add_argument(
        "--resamples",
        type=int,
        default=2000,
        help="bootstrap draws of the drives for the 90 %% intervals (0: none)",
    )
    p.set_defaults(func=cmd_compare_split)

    p = sub.add_parser(
        "crossview-stats",
        help="a front end's errors against the truth: the figures a fusion preset takes",
    )
    p.add_argument(
        "--drive",
        type=Path,
        nargs="+",
        required=True,
        help="drive folder(s) with ground truth; several are pooled",
    )
    p.add_argument("--config", default="network", help="fusion preset (configs/fusion) or YAML")
    _add_per_drive_sources(p)
    p.add_argument(
        "--inlier-m",
        type=float,
        default=5.0,
        help="rows within this distance of the truth feed the correlation times",
    )
    p.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    p.set_defaults(func=cmd_crossview_stats)

    p = sub.add_parser(
        "fit-noise", help="fit a fusion preset's noise models on drives with ground truth"
    )
    p.add_argument(
        "--drive",
        type=Path,
        nargs="+",
        required=True,
        help="drive folder(s) with ground truth (a data set's val drives, never "
        "the evaluation drives); pooled",
    )
    _add_per_drive_sources(p)
    p.add_argument(
        "--vo",
        type=Path,
        nargs="+",
        default=None,
        help="visual-odometry pose file per drive, instead of odometry.csv",
    )
    p.add_argument(
        "--base",
        default="default",
        help="fusion preset (configs/fusion) or YAML whose other settings are kept",
    )
    p.add_argument("--name", default=None, help="name of the new preset (default: --out's stem)")
    p.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="the network the crossview.csv files came from (recorded with its sha256)",
    )
    p.add_argument(
        "--correlation",
        choices=("integrated", "e-folding"),
        default="integrated",
        help="cross-view correlation time: the AR(1) with the errors' integrated "
        "autocorrelation time (default), or the lag where it falls to 1/e",
    )
    p.add_argument(
        "--error-model",
        choices=("inflate", "ar1_chain"),
        default=None,
        help="how the graph uses the fitted correlation times (crossview.error_model; "
        "default: the base's)",
    )
    p.add_argument(
        "--claim-model",
        choices=("power", "scale"),
        default="power",
        help="cross-view covariance from the claim: per axis a fitted power of the claimed "
        "variance and a fitted share of its correlation between axes (default), or the "
        "claim's shape with a scale per axis",
    )
    p.add_argument(
        "--no-score-power",
        action="store_true",
        help="leave the rows' score out of the cross-view covariance (by default each "
        "axis's variance also follows a fitted power of the score, the network's mean "
        "confidence)",
    )
    p.add_argument(
        "--no-adapt",
        action="store_true",
        help="leave crossview.adapt off (by default the fit drives' residual variance "
        "factors are measured under the fitted preset, and the batch's reported covariance "
        "follows a drive's own factors relative to them; never with --crossview-offset)",
    )
    p.add_argument(
        "--crossview-offset",
        action="store_true",
        help="also fit a slowly varying cross-view offset (the preset's crossview.bias, "
        "enabled: docs/fusion.md)",
    )
    p.add_argument("--out", type=Path, required=True, help="the preset YAML to write")
    p.set_defaults(func=cmd_fit_noise)


def drive_inputs(args):
    """The :class:`fusion.commands.DriveInputs` of the flags ``_common`` adds."""
    from fusion.commands import DriveInputs

    return DriveInputs(
        args.drive,
        config=args.config,
        sidecars=args.sidecars,
        gps=args.gps,
        odometry=args.odometry,
        vo=args.vo,
        crossview=args.crossview,
        use_gps=not args.no_gps,
        use_crossview=not args.no_crossview,
    )


def _print_warnings(warnings: list[str]) -> int:
    for line in warnings:
        print(f"warning: {line}", file=sys.stderr)
    return 0


def cmd_smooth(args) -> int:
    from fusion.commands import smooth_drive

    return _print_warnings(smooth_drive(drive_inputs(args), args.out))


def cmd_track(args) -> int:
    from fusion.commands import track_drive

    if args.frontend == "network":
        return _track_network(args)
    if args.checkpoint is not None or args.refine is not None or args.tta != "none":
        raise ConfigError(
            "--checkpoint, --refine and --tta are for --frontend network (the network in the loop)"
        )
    if args.device != "auto" or args.precision != "fp32":
        raise ConfigError(
            "--device and --precision are for --frontend network (it runs the network)"
        )
    if args.satellite is not None or args.zoom is not None:
        raise ConfigError("--satellite and --zoom are for --frontend network (it cuts the patches)")
    warnings = track_drive(
        drive_inputs(args),
        args.out,
        fixed_lag_s=args.fixed_lag,
        latency_frames=args.latency_frames,
        lags_s=args.lags,
    )
    return _print_warnings(warnings)


def _track_network(args) -> int:
    """``satfuse track --frontend network``: the network in the tracking loop."""
    from fusion.commands import track_drive_with_network
    from fusion.demo import DEFAULT_CHECKPOINT

    if args.fixed_lag is not None or args.latency_frames is not None:
        raise ConfigError("--fixed-lag and --latency-frames apply to --frontend crossview only")
    if args.crossview is not None:
        raise ConfigError(
            "--crossview is read by --frontend crossview only: the network makes "
            "the cross-view results in the loop"
        )
    warnings = track_drive_with_network(
        drive_inputs(args),
        args.out,
        args.checkpoint or DEFAULT_CHECKPOINT,
        network=network_options(args),
        lags_s=args.lags,
    )
    return _print_warnings(warnings)


def cmd_compare_split(args) -> int:
    from fusion.split import compare_split

    _, warnings = compare_split(
        args.dataset,
        args.split,
        args.out,
        config=args.config,
        sidecars_root=args.sidecars,
        resamples=args.resamples,
    )
    return _print_warnings(warnings)


def cmd_compare(args) -> int:
    from fusion.commands import compare_drive
    from fusion.export import export_folder, parse_formats

    formats = parse_formats(args.export) if args.export is not None else ()
    warnings = compare_drive(drive_inputs(args), args.out, lag_check_every=args.lag_check)
    if formats:
        paths = export_folder(args.out, formats)
        print(f"-> {len(paths)} files ({', '.join(formats)}) in {args.out}")
    return _print_warnings(warnings)


def cmd_crossview_stats(args) -> int:
    """Prints (and with ``--out`` writes) :func:`fusion.commands.crossview_stats`."""
    from fusion.commands import crossview_stats
    from sequences.io import atomic_write

    stats = crossview_stats(
        args.drive,
        config=args.config,
        sidecars=args.sidecars,
        crossview=args.crossview,
        inlier_m=args.inlier_m,
    )
    text = json.dumps(stats, indent=2)
    print(text)
    if args.out is not None:
        with atomic_write(args.out) as f:
            f.write(text + "\n")
    return 0


def cmd_fit_noise(args) -> int:
    from fusion.commands import fit_noise_preset

    fit_noise_preset(
        args.drive,
        args.out,
        base=args.base,
        name=args.name,
        sidecars=args.sidecars,
        crossview=args.crossview,
        vo=args.vo,
        checkpoint=args.checkpoint,
        correlation=args.correlation,
        crossview_offset=args.crossview_offset,
        claim_model=args.claim_model,
        score_power=not args.no_score_power,
        adapt=not args.no_adapt,
        error_model=args.error_model,
        command=shlex.join(["satfuse", *sys.argv[1:]]),
    )
    return 0


def _add_per_drive_sources(p) -> None:
    """``--sidecars`` and ``--crossview``, one per ``--drive`` (commands that pool drives)."""
    for flag, what in (
        ("--sidecars", "sidecar folder per drive (default: each drive)"),
        ("--crossview", "crossview.csv per drive (overrides --sidecars)"),
    ):
        p.add_argument(flag, type=Path, nargs="+", default=None, help=what)
