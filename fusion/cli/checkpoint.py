"""``python -m fusion.cli.checkpoint export SRC DST [--metrics-json EVAL_JSON]``: a compact,
resumable copy of a checkpoint for shipping (:func:`flownet.checkpoint.export_checkpoint`),
with the noise-model calibration of an eval's metrics JSON embedded."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sequences.errors import InputError, SatfuseError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m fusion.cli.checkpoint")
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export", help="compact, resumable copy for shipping")
    e.add_argument("src")
    e.add_argument("dst")
    e.add_argument("--metrics-json", default=None, help="eval JSON whose 'calibration' to embed")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from flownet.checkpoint import export_checkpoint  # torch

    try:
        calib = None
        if args.metrics_json:
            try:
                calib = json.loads(Path(args.metrics_json).read_text()).get("calibration")
            except (OSError, ValueError) as exc:
                raise InputError(args.metrics_json, f"cannot read the eval JSON ({exc})") from exc
        n = export_checkpoint(args.src, args.dst, calib)
    except SatfuseError as exc:
        print(f"checkpoint {args.cmd}: error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.dst}: {n / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
