"""``satfuse bench``: the speed and memory figures as one JSON (:func:`fusion.bench.run_bench`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .network import add_device_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="speed and memory figures as one JSON")
    p.add_argument("--out", type=Path, default=Path("bench.json"))
    p.add_argument("--quick", action="store_true", help="smaller workloads (for a smoke test)")
    p.add_argument(
        "--long",
        action="store_true",
        help="also the long-drive section: a one-hour drive tracked online, batch "
        "smoothing of 50,000 frames (about 15 minutes)",
    )
    p.add_argument(
        "--only",
        nargs="*",
        default=None,
        help="sections to run (network localize fusion rendering satmap loader bags long)",
    )
    add_device_args(p, precision=False)  # the network sections'
    p.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    from fusion.bench import run_bench, write_bench  # its sections load torch and gtsam

    result = run_bench(quick=args.quick, only=args.only, long=args.long, device=args.device)
    write_bench(args.out, result)
    for name, sec in result.items():
        if isinstance(sec, dict) and "status" in sec:
            print(
                f"{name:10s} {sec['status']}"
                + (f": {sec.get('reason')}" if sec["status"] != "ok" else "")
            )
    print(f"-> {args.out}")
    return 0
