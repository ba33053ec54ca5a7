"""``satfuse demo``: the embedded default end to end (:func:`fusion.demo.run_demo`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .network import add_device_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the embedded default, end to end")
    p.add_argument("--out", type=Path, default=Path("demo_out"))
    p.add_argument("--config", default="default", help="demo preset (configs/demo) or YAML")
    p.add_argument(
        "--cache", type=Path, default=None, help="cache folder (default ~/.cache/satfuse)"
    )
    add_device_args(p, precision=False)
    p.set_defaults(func=cmd_demo)


def cmd_demo(args) -> int:
    from fusion.demo import default_cache_dir, load_demo_config, run_demo

    cfg = load_demo_config(args.config)
    run_demo(args.out, cfg, args.cache or default_cache_dir() / "demo", device=args.device)
    return 0
