"""``satfuse export``: a TUM trajectory as GeoJSON, KML, GPX or CSV for map viewers.

The handler imports :mod:`fusion.export` when it runs, so ``satfuse --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

FORMAT_HELP = "geojson, kml, gpx, csv; several comma-separated (geojson,kml,gpx,csv)"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="a trajectory (TUM file) as GeoJSON / KML / GPX / CSV in WGS-84 for map viewers",
        description=(
            "Write a TUM trajectory (satfuse's smooth / track / compare outputs, or any TUM "
            "file in a drive's ENU frame) as GeoJSON, KML, GPX or CSV in WGS-84 latitude and "
            "longitude, with time, heading and, where NAME.cov.csv lies beside NAME.tum, the "
            "95 % position ellipse per pose. Not `satfuse export-drive`, which turns a Ford or "
            "Oxford data set split into a drive folder."
        ),
    )
    p.add_argument("trajectory", type=Path, metavar="TRAJ.tum", help="TUM trajectory file")
    p.add_argument("--format", required=True, metavar="F", help=FORMAT_HELP)
    p.add_argument(
        "--datum-from",
        type=Path,
        default=None,
        metavar="DRIVE",
        help="drive folder whose datum the trajectory is about (first OXTS fix, else first "
        "GPS fix); needed where the TUM file has no '# datum' line, checked where it has",
    )
    p.add_argument(
        "--sidecars",
        type=Path,
        default=None,
        help="with --datum-from: folder holding the drive's gps.csv (default: the drive)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="file to write (one format) or folder (several); default: beside TRAJ.tum, "
        "TRAJ.geojson / .kml / .gpx / .wgs84.csv",
    )
    p.add_argument(
        "--html",
        type=Path,
        default=None,
        metavar="LEAFLET",
        help="also write a page beside the GeoJSON (NAME.html) that draws it with the Leaflet "
        "of this local folder (`npm install leaflet` folder or its dist/); needs geojson",
    )
    p.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    from fusion.export import drive_datum_of, export_trajectory, parse_formats
    from sequences.errors import ConfigError

    formats = parse_formats(args.format)
    if args.sidecars is not None and args.datum_from is None:
        raise ConfigError("--sidecars names the drive's gps.csv folder: give --datum-from DRIVE")
    datum = None
    if args.datum_from is not None:
        datum = drive_datum_of(args.datum_from, args.sidecars)
    track, paths = export_trajectory(
        args.trajectory,
        formats,
        out=args.out,
        datum=datum,
        datum_from=f"drive {args.datum_from}",
        leaflet=args.html,
    )
    if not track.absolute_time:
        print(
            "note: times are not UTC epoch seconds (before 1990): written as t only",
            file=sys.stderr,
        )
    for path in paths:
        print(path)
    return 0
