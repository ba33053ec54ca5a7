"""The ``satfuse`` console script: a thin argparse shell over the library functions.

One module per command group registers its sub-commands (``register(subparsers)``); a
handler parses, calls a library function and prints. Handlers import the libraries that
load torch, gtsam, matplotlib or OpenCV only when they run, so ``satfuse --help`` stays
fast. Every :class:`sequences.errors.SatfuseError` becomes one line on stderr and exit
status 2.
"""

from __future__ import annotations

import argparse
import os
import sys

from sequences.errors import SatfuseError

from . import bag, bench, data, demo, export, fusion, maps, network

#: the sub-commands in the order ``satfuse --help`` lists them
REGISTRARS = (
    data.register,  # inspect, sensors, export-drive, simulate
    bag.register,  # import-bag
    network.register,  # train, eval
    fusion.register,  # smooth, track, compare, crossview-stats, fit-noise
    export.register,  # export
    network.register_localize,  # localize
    demo.register,  # demo
    maps.register,  # map info, map cut
    bench.register,  # bench
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="satfuse",
        description="Localize a vehicle against satellite imagery: cross-view network + factor-graph fusion.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in REGISTRARS:
        register(sub)
    return parser


def _say(line: str) -> None:
    """One line on stderr, on a line of its own: a progress bar left open by the failed
    command is cleared first and drawn again below it (tqdm's ``write``)."""
    from tqdm import tqdm

    tqdm.write(line, file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SatfuseError as exc:
        _say(f"satfuse {args.command}: error: {exc}")
        return 2
    except KeyboardInterrupt:
        _say(f"satfuse {args.command}: interrupted")
        return 130
    except BrokenPipeError:
        # The reader went away (``satfuse ... | head``): no traceback, and none at exit when
        # Python flushes stdout again (the recipe of the signal module's documentation).
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
