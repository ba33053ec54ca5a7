"""Sub-commands of floor 1: ``inspect``, ``sensors``, ``export-drive`` (and ``simulate``, from the
synthetic-town module)."""

from __future__ import annotations

import argparse
import importlib
import os
from pathlib import Path

from .errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="what a drive holds, with a plot of its track")
    p.add_argument("drive", type=Path, help="drive folder in the KITTI raw layout")
    p.add_argument(
        "--sidecars",
        type=Path,
        default=None,
        help="folder of gps/odometry/crossview CSVs (default: the drive)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="PNG to write (default: ./<drive>_track.png)"
    )
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser(
        "sensors", help="simulate GPS, odometry (and cross-view) sidecars from ground truth"
    )
    p.add_argument("--drive", type=Path, required=True)
    p.add_argument(
        "--gps", default="consumer", help="GPS preset name or YAML (configs/sensors/gps)"
    )
    p.add_argument(
        "--odometry",
        default="wheel",
        help="odometry preset name or YAML (configs/sensors/odometry)",
    )
    p.add_argument(
        "--crossview",
        default=None,
        help="cross-view preset (configs/sensors/crossview); omitted: none",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", type=Path, default=None, help="folder for the CSVs (default: the drive folder)"
    )
    p.set_defaults(func=cmd_sensors)

    p = sub.add_parser(
        "export-drive",
        help="a Ford log or Oxford traversal split as a drive folder (ground truth, times)",
    )
    p.add_argument("--data", type=Path, required=True, help="Ford or Oxford data set folder")
    p.add_argument("--split", required=True, help="Ford log<N>-test|train, Oxford val|test1..3")
    p.add_argument("--out", type=Path, required=True, help="drive folder to write")
    p.add_argument(
        "--nominal-speed",
        type=float,
        default=8.0,
        help="Oxford (rows carry no times): m/s at which the frames are taken to be driven",
    )
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=cmd_export_drive)

    # The synthetic-town generator registers `simulate` when it is present.
    try:
        synth = importlib.import_module("sequences.commands_synth")
    except ModuleNotFoundError as exc:
        if exc.name != "sequences.commands_synth":
            raise
    else:
        synth.register(sub)


def cmd_inspect(args: argparse.Namespace) -> int:
    from .inspect_drive import plot_track, summarize
    from .kitti_raw import open_drive

    if (args.drive / "dataset.json").is_file():
        return _inspect_dataset(args)
    drive = open_drive(args.drive)
    summary = summarize(drive, args.sidecars)
    for line in summary.lines():
        print(line)
    out = args.out or Path.cwd() / f"{drive.name}_track.png"
    plot_track(drive, out, args.sidecars)
    print(f"track plot     {out}")
    contact = _contact_sheet(drive, out)
    if contact is not None:
        print(f"contact sheet  {contact}")
    return 0


def _inspect_dataset(args: argparse.Namespace) -> int:
    """A training-pair data set: its splits and a contact sheet of pairs."""
    import json

    from .highlyaccurate import read_split_file
    from .synth.contact import contact_sheet

    root = args.drive
    meta = json.loads((root / "dataset.json").read_text())
    print(f"data set       {root}")
    for split in ("train", "val", "test1", "test2"):
        f = root / f"{split}.txt"
        if f.is_file():
            print(f"{split + '.txt':<14} {len(read_split_file(f))} pairs")
    noise = meta.get("noise_ranges")
    if noise:
        print(f"test noise     {noise}")
    out = args.out or Path.cwd() / f"{root.name}_contact.png"
    print(f"contact sheet  {contact_sheet(root, out)}")
    return 0


def _contact_sheet(drive, track_png: Path) -> Path | None:
    """Ground images beside their satellite patches, for drives that have both."""
    if not (drive.has_images and (drive.path / "satellite" / "mosaic.json").is_file()):
        return None
    try:
        synth = importlib.import_module("sequences.synth.contact")
    except ModuleNotFoundError:
        return None
    out = track_png.with_name(track_png.stem.replace("_track", "") + "_contact.png")
    return synth.contact_sheet(drive.path, out)


def cmd_sensors(args: argparse.Namespace) -> int:
    from .frames import geodetic_to_enu
    from .kitti_raw import open_drive
    from .sensors import load_gps_preset, load_odometry_preset, simulate_gps, simulate_odometry
    from .sidecars import write_gps_csv, write_odometry_csv

    drive = open_drive(args.drive)
    if not drive.has_ground_truth:
        raise InputError(drive.path, "sensor simulation needs ground truth (oxts/) in the drive")
    gps_preset = load_gps_preset(args.gps)
    odo_preset = load_odometry_preset(args.odometry)
    cv_preset = None
    if args.crossview is not None:
        from .crossview_sim import load_crossview_preset

        cv_preset = load_crossview_preset(args.crossview)
    out = Path(args.out or drive.path)
    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise InputError(out, "output folder is not writable (use --out)")
    datum = drive.datum
    oxts = drive.oxts
    pos = geodetic_to_enu(oxts["lat"], oxts["lon"], oxts["alt"], datum)
    poses = drive.poses_enu(datum)
    gps = simulate_gps(drive.t_s, pos, datum, gps_preset, args.seed)
    odo = simulate_odometry(drive.t_s, poses, odo_preset, args.seed)
    write_gps_csv(out / "gps.csv", gps.fixes)
    write_odometry_csv(out / "odometry.csv", odo.rows)
    print(
        f"gps.csv        {len(gps.fixes)} fixes ({gps_preset.name}, seed {args.seed}) -> {out / 'gps.csv'}"
    )
    print(f"odometry.csv   {len(odo.rows)} rows ({odo_preset.name}, scale {odo.speed_scale:.4f}, "
          f"yaw-rate bias {odo.yaw_rate_bias_radps:+.5f} rad/s) -> {out / 'odometry.csv'}")  # fmt: skip
    if cv_preset is not None:
        from .crossview_sim import simulate_crossview
        from .sidecars import write_crossview_csv

        rows = simulate_crossview(poses, drive.t_s, datum, cv_preset, args.seed)
        write_crossview_csv(out / "crossview.csv", rows)
        print(f"crossview.csv  {len(rows)} rows ({args.crossview}) -> {out / 'crossview.csv'}")
    return 0


def cmd_export_drive(args: argparse.Namespace) -> int:
    from .split_drive import open_split_track, write_split_drive

    if not args.nominal_speed > 0:
        raise InputError(args.data, f"--nominal-speed {args.nominal_speed}: must be positive")
    track = open_split_track(args.data, args.split, args.nominal_speed)
    out = write_split_drive(track, args.out, overwrite=args.overwrite)
    span_s = (track.t_ns[-1] - track.t_ns[0]) / 1e9
    times = (f"nominal times at {track.nominal_speed_mps:g} m/s" if track.nominal_times
             else "times from the image names")  # fmt: skip
    print(
        f"{track.layout} {track.split}: {len(track)} frames over {span_s:.1f} s ({times}) -> {out}"
    )
    print(f"next: satfuse sensors --drive {out}; satfuse eval ... --crossview-drive {out}; "
          f"satfuse compare --drive {out}")  # fmt: skip
    return 0
