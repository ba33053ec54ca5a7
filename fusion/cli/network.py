"""Network commands: ``train``, ``eval`` and ``localize`` (the network over a drive).

The handlers import flownet and the front end (torch) when they run, so that
``satfuse --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sequences.errors import ConfigError

from .maps import add_satellite_args


def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train the dense-flow cross-view network")
    add_train_args(p)
    p.set_defaults(func=run_train)
    p = subparsers.add_parser("eval", help="the paper's metrics table for a checkpoint on a split")
    add_eval_args(p)
    p.set_defaults(func=run_eval)


def _int_at_least(lo: int):
    """An argparse type: an integer >= ``lo`` (argparse prints one line and exits 2 otherwise)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"must be at least {lo}, got {value}")
        return value

    return parse


def add_device_args(p: argparse.ArgumentParser, precision: bool = True) -> None:
    """``--device`` (and ``--precision``) of every command that runs the network."""
    p.add_argument(
        "--device",
        default="auto",
        help="where the network runs: auto (a GPU when torch sees one, else the CPU), cpu, "
        "cuda or cuda:N",
    )
    if precision:
        p.add_argument(
            "--precision",
            default="fp32",
            choices=["fp32", "bf16", "fp16"],
            help="arithmetic of the network's layers (autocast; the correlation and the pose "
            "solve stay float32/float64): bf16 on recent GPUs or CPUs, fp16 on GPUs only",
        )


def _bool_flag(p: argparse.ArgumentParser, name: str, what: str) -> None:
    """``--NAME`` / ``--no-NAME`` (default: the config's)."""
    p.add_argument(
        f"--{name}",
        dest=name.replace("-", "_"),
        action=argparse.BooleanOptionalAction,
        default=None,
        help=f"{what} (default: the config's)",
    )


def add_train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="preset name (configs/flownet/) or YAML path")
    p.add_argument(
        "--data",
        required=True,
        help="data set folder from 'satfuse simulate --dataset' (several, comma-separated: "
        "train on the union of their train splits, validate on the first), or 'synthetic[:TOWNS]'",
    )
    p.add_argument("--out", required=True, help="run folder (checkpoint.pt, log.csv)")
    p.add_argument(
        "--resume", action="store_true", help="continue OUT/checkpoint.pt (same config only)"
    )
    p.add_argument("--init", default=None, help="start from the weights of this checkpoint")
    p.add_argument(
        "--train-split",
        default="train",
        help="split trained on: train (satfuse, KITTI, Oxford; VIGOR cross-area), "
        "same-train (VIGOR same-area), log<N>-train (Ford)",
    )
    p.add_argument(
        "--val-split",
        default="val",
        help="split validated on after each epoch (best.pt): val, same-val (VIGOR); '' for "
        "none (Ford has no val split)",
    )
    p.add_argument(
        "--time-limit-min",
        type=float,
        default=None,
        help="stop (with a checkpoint) after this long",
    )
    p.add_argument("--max-steps", type=int, default=None, help="at most this many more steps")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    add_device_args(p)
    p.add_argument(
        "--workers",
        type=_int_at_least(0),
        default=None,
        help="data-loader processes preparing batches (default: the config's num_workers)",
    )
    p.add_argument(
        "--prefetch-factor",
        type=_int_at_least(1),
        default=None,
        help="batches each worker keeps ready (default: the config's)",
    )
    _bool_flag(p, "pin-memory", "pinned host memory for asynchronous copies to the GPU")
    _bool_flag(p, "persistent-workers", "keep the loader's processes between passes")
    p.add_argument("--no-progress", action="store_true")


def loader_overrides(args) -> dict:
    """The data-loader fields ``satfuse train``'s flags set (None: the config's)."""
    return {
        "num_workers": args.workers,
        "prefetch_factor": args.prefetch_factor,
        "pin_memory": args.pin_memory,
        "persistent_workers": args.persistent_workers,
    }


def run_train(args) -> int:
    from flownet.config import load_flownet_config
    from flownet.train import train

    cfg = load_flownet_config(args.config)
    summary = train(
        cfg,
        args.data,
        args.out,
        resume=args.resume,
        init_from=args.init,
        time_limit_s=None if args.time_limit_min is None else 60.0 * args.time_limit_min,
        max_steps=args.max_steps,
        threads=args.threads,
        progress=not args.no_progress,
        device=args.device,
        precision=args.precision,
        loader=loader_overrides(args),
        train_split=args.train_split,
        val_split=args.val_split or None,
    )
    print(json.dumps(summary, indent=2, default=str))
    return 0


def add_eval_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--checkpoint",
        default=None,
        help="trained weights (method 'network'; default: the shipped weights for the data "
        "set's camera, checkpoints/cpu-small.pt or cpu-small-pano.pt)",
    )
    p.add_argument("--config", default=None, help="sizes for method 'ipm-ncc' (default cpu-small)")
    p.add_argument(
        "--refine",
        default=None,
        metavar="CKPT",
        help="a refinement checkpoint (a cpu-small-fine run) run on a patch re-cut at "
        "each first-stage estimate (flownet/two_stage.py); the table is the refined pose's",
    )
    p.add_argument("--data", required=True, help="data set folder, or 'synthetic[:TOWNS]'")
    p.add_argument(
        "--split",
        default="test2",
        help="split(s), comma-separated: test1 | test2 | val (satfuse, KITTI); "
        "[same-|cross-]test (VIGOR); log1-test,log2-test (Ford); test1,test2,test3 (Oxford)",
    )
    p.add_argument(
        "--orientation",
        default="aligned",
        choices=["aligned", "unknown", "both"],
        help="panoramas: known heading (aligned), unknown (random heading in "
        "+-rotation-range-deg, found by a heading search) or both (the rows of the paper's Table 3)",
    )
    p.add_argument(
        "--unknown-orientation",
        action="store_true",
        help="same as --orientation unknown",
    )
    p.add_argument(
        "--heading-hypotheses",
        type=_int_at_least(1),
        default=16,
        help="unknown orientation: headings searched (the panorama rolled by 360/N deg steps; "
        "16 leaves each within 11.25 deg of one; cpu-small-pano trains on +-30)",
    )
    p.add_argument(
        "--rotation-range-deg",
        type=float,
        default=180.0,
        help="unknown orientation: headings drawn uniform in +-this (VIGOR: 180)",
    )
    p.add_argument(
        "--heading-select",
        default="correlation",
        choices=["correlation", "score", "residual"],
        help="unknown orientation: the hypothesis kept is the one with the largest feature "
        "correlation at its answer (default), mean confidence, or smallest Procrustes variance",
    )
    p.add_argument(
        "--heading-refine",
        type=_int_at_least(0),
        default=1,
        help="unknown orientation: the best K hypotheses are run again with the panorama "
        "rolled to their heading, and the best of those answers is kept (0: the best "
        "hypothesis's own answer)",
    )
    p.add_argument("--method", default="network", choices=["network", "ipm-ncc"])
    p.add_argument("--limit", type=int, default=None, help="at most N frames")
    p.add_argument(
        "--every", type=int, default=1, help="every K-th frame of the split (a uniform subset)"
    )
    p.add_argument("--iters", type=int, default=None, help="GRU iterations (default: the config's)")
    p.add_argument(
        "--calibrate-on", default="val", help="split to fit the covariance scale on ('' = none)"
    )
    p.add_argument(
        "--calibration-frames",
        type=_int_at_least(1),
        default=256,
        help="frames of the calibration split the noise model is fitted on, spread over it",
    )
    p.add_argument(
        "--inference-ablation",
        action="append",
        default=[],
        choices=["no-confidence", "zero-flow-init", "full-res-pose"],
        help="change one part of the trained network at inference (repeatable): Procrustes "
        "weights = visibility only, the GRU started at zero flow, or the pose solved on the "
        "upsampled pixels' flow instead of the cells' (not the paper's retrained ablations; "
        "cheap ones that say what each part is worth to these weights)",
    )
    p.add_argument(
        "--tta",
        default="none",
        choices=["none", "mirror"],
        help="test-time augmentation: 'mirror' runs each frame and its mirror image and "
        "averages the two poses (twice the cost; flownet/tta.py)",
    )
    p.add_argument(
        "--crossview-drive",
        default=None,
        help="a drive written from this split by `satfuse export-drive`: write the estimates "
        "into its crossview.csv (for satfuse compare)",
    )
    p.add_argument("--viz", type=int, default=0, help="write N figures like the paper's Fig. 5")
    p.add_argument("--out", default=None, help="folder for metrics.json, per-frame CSV and figures")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--batch-size", type=int, default=4)
    add_device_args(p)


def eval_options(args):
    """The :class:`flownet.evaluate.EvalOptions` of ``satfuse eval``'s flags."""
    from flownet.evaluate import EvalOptions

    return EvalOptions(
        limit=args.limit,
        every=args.every,
        batch_size=args.batch_size,
        iters=args.iters,
        calibrate_on=args.calibrate_on or None,
        calibration_frames=args.calibration_frames,
        viz=args.viz,
        out_dir=args.out,
        heading_select=args.heading_select,
        heading_refine=args.heading_refine,
    )


def orientation_of(args) -> str:
    """``satfuse eval``'s orientation: ``--unknown-orientation`` is ``--orientation unknown``."""
    return "unknown" if args.unknown_orientation else args.orientation


def run_eval(args) -> int:
    import torch

    if args.method == "network" and not args.checkpoint and args.data.split(":")[0] != "synthetic":
        # No weights named: the shipped ones for the data set's camera (pinhole or panorama).
        from flownet.checkpoint import shipped_checkpoint
        from sequences.datasets.layout import dataset_camera_model

        args.checkpoint = str(shipped_checkpoint(dataset_camera_model(args.data)))
        print(f"eval: --checkpoint {args.checkpoint} (shipped weights)", file=sys.stderr)
    if args.method == "network" and not args.checkpoint:
        raise ConfigError("eval: --checkpoint is required for method 'network'")

    from flownet.eval_checkpoint import evaluate_checkpoint, evaluate_ipm_ncc

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.method == "ipm-ncc":
        result = evaluate_ipm_ncc(
            args.data,
            args.split,
            config=args.config,
            limit=args.limit,
            every=args.every,
            out_dir=args.out,
        )
    else:
        result = evaluate_checkpoint(
            args.checkpoint,
            args.data,
            args.split,
            eval_options(args),
            orientation=orientation_of(args),
            heading_hypotheses=args.heading_hypotheses,
            rotation_range_deg=args.rotation_range_deg,
            refine=args.refine,
            inference_ablation=tuple(args.inference_ablation),
            tta=args.tta,
            crossview_drive=args.crossview_drive,
            device=args.device,
            precision=args.precision,
        )
    runs = result.get("runs") or {}
    tables = {k: r["table"] for k, r in runs.items()} if len(runs) > 1 else result["table"]
    json.dump(tables, sys.stdout, indent=2)
    print()
    if result.get("paper_table"):
        print(result["paper_table"])
    if result.get("crossview_csv"):
        print(f"crossview.csv  {result['crossview_csv']}", file=sys.stderr)
    return 0


def add_refine_tta_args(p: argparse.ArgumentParser, refine_help: str, tta_help: str) -> None:
    """``--refine CKPT`` and ``--tta`` of the commands that run the network over a drive."""
    p.add_argument("--refine", type=Path, default=None, metavar="CKPT", help=refine_help)
    p.add_argument("--tta", default="none", choices=["none", "mirror"], help=tta_help)


def network_options(args):
    """The :class:`fusion.frontend.NetworkOptions` of the flags ``add_refine_tta_args``,
    ``add_device_args``, ``add_satellite_args`` and ``--threads`` add."""
    from fusion.frontend import NetworkOptions

    return NetworkOptions(
        threads=args.threads,
        refine=args.refine,
        tta=args.tta,
        device=args.device,
        precision=args.precision,
        satellite=args.satellite,
        zoom=args.zoom,
    )


def register_localize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("localize", help="the network over every frame of a drive -> crossview.csv")
    p.add_argument("--drive", type=Path, required=True)
    p.add_argument("--checkpoint", type=Path, default=None)  # None: fusion.demo.DEFAULT_CHECKPOINT
    add_refine_tta_args(
        p,
        refine_help="a refinement stage run on a patch re-cut at each first estimate",
        tta_help="'mirror': each frame and its mirror image averaged (twice the time)",
    )
    p.add_argument(
        "--sidecars",
        type=Path,
        default=None,
        help="folder with gps.csv (and odometry.csv); default the drive",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="CSV to write (default: <sidecars>/crossview.csv; with --prior-heading "
        "smoothed <sidecars>/crossview_offline.csv, which compare's and smooth's offline "
        "methods take)",
    )
    p.add_argument(
        "--prior-heading",
        choices=("causal", "smoothed"),
        default="causal",
        help="heading of each frame's query prior: causal (the GPS/odometry filter, no "
        "future data; rows for online tracking) or smoothed (the whole drive's "
        "GPS/odometry smoother, known from the first frame; rows for offline smoothing "
        "only)",
    )
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--threads", type=int, default=None)
    add_device_args(p)
    add_satellite_args(p)
    p.set_defaults(func=cmd_localize)


def cmd_localize(args) -> int:
    from fusion.demo import DEFAULT_CHECKPOINT
    from fusion.frontend import declined_lines, localize
    from fusion.inputs import OFFLINE_CROSSVIEW_CSV

    side = args.sidecars or args.drive
    default = OFFLINE_CROSSVIEW_CSV if args.prior_heading == "smoothed" else "crossview.csv"
    out = args.out or Path(side) / default
    res = localize(
        args.drive,
        args.checkpoint or DEFAULT_CHECKPOINT,
        out,
        sidecar_dir=args.sidecars,
        batch_size=args.batch_size,
        network=network_options(args),
        prior_heading=args.prior_heading,
    )
    print(f"prior          {res.prior_description}")
    print(
        f"localized      {res.rows_written} of {res.frames} frames in {res.seconds:.1f} s "
        f"({res.frames / max(res.seconds, 1e-9):.1f} frames/s) -> {out}"
    )
    for line in declined_lines(res.declined):
        print(f"declined       {line}")
    return 0
