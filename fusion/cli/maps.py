"""``satfuse map info`` and ``satfuse map cut``: what a map file covers, and one patch of it;
``--satellite MAP [--zoom Z]`` for the commands that cut patches from a drive's imagery."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_satellite_args(p: argparse.ArgumentParser, note: str = "") -> None:
    """``--satellite MAP`` and ``--zoom Z``: a GeoTIFF or an XYZ tile folder to cut the
    network's patches from instead of the drive's own imagery."""
    p.add_argument(
        "--satellite",
        type=Path,
        default=None,
        metavar="MAP",
        help="a GeoTIFF orthophoto or an XYZ tile folder (<zoom>/<x>/<y>.png|jpg) to cut the "
        f"network's patches from (default: the drive's own mosaic or tiles){note}",
    )
    p.add_argument(
        "--zoom",
        type=int,
        default=None,
        help="the zoom of --satellite's tile folder (needed when it holds several)",
    )


def _map_args(q: argparse.ArgumentParser) -> None:
    q.add_argument("path", type=Path, metavar="MAP", help="a GeoTIFF or an XYZ tile folder")
    q.add_argument("--zoom", type=int, default=None, help="tile folder: the zoom to read")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("map", help="map files (GeoTIFF, XYZ tiles): what they cover, one patch")
    msub = p.add_subparsers(dest="map_command", metavar="MAP_COMMAND", required=True)

    q = msub.add_parser("info", help="bounds (WGS84), resolution, CRS and size of a map")
    _map_args(q)
    q.set_defaults(func=cmd_map_info)

    q = msub.add_parser(
        "cut",
        help="write the heading-up patch the network would get at a position (alignment check)",
        description="Write the heading-up patch around (--lat, --lon) as a PNG: the top of the "
        "image points along --heading, in compass degrees (0 = north, 90 = east, clockwise). "
        "Inside the library, headings are yaw in radians counter-clockwise from east "
        "(yaw = radians(90 - heading)).",
    )
    _map_args(q)
    q.add_argument("--lat", type=float, required=True, help="patch centre, WGS84 degrees")
    q.add_argument("--lon", type=float, required=True, help="patch centre, WGS84 degrees")
    q.add_argument(
        "--heading",
        type=float,
        default=0.0,
        help="compass degrees, clockwise from north (0 north-up, 90 east-up); default 0",
    )
    q.add_argument(
        "--size", type=int, default=192, help="patch side, pixels (default 192: cpu-small's)"
    )
    q.add_argument(
        "--m-per-px",
        type=float,
        default=0.5,
        help="patch resolution, metres per pixel (default 0.5: cpu-small's)",
    )
    q.add_argument("--out", type=Path, required=True, help="the PNG to write")
    q.set_defaults(func=cmd_map_cut)


def cmd_map_info(args) -> int:
    from sequences.satsource import open_map

    for line in open_map(args.path, args.zoom).info().lines():
        print(line)
    return 0


def cmd_map_cut(args) -> int:
    from sequences.satsource import cut_map_patch

    res = cut_map_patch(
        args.path,
        args.out,
        lat_deg=args.lat,
        lon_deg=args.lon,
        heading_deg=args.heading,
        size_px=args.size,
        m_per_px=args.m_per_px,
        zoom=args.zoom,
    )
    print(
        f"patch {args.size} x {args.size} px at {args.m_per_px:g} m/px "
        f"({args.size * args.m_per_px:.1f} m), heading {args.heading:g} deg up -> {res}"
    )
    return 0
