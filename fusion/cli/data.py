"""Drive and data-set commands: ``inspect``, ``sensors``, ``export-drive``, ``simulate``.

The handlers import :mod:`sequences.commands` and the synthetic-town library when they run,
so that ``satfuse --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sequences.errors import ConfigError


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
        description="Write a Ford log or Oxford traversal split as a drive folder in the KITTI "
        "raw layout (ground truth and times), which every command takes. To write a "
        "trajectory for map viewers (GeoJSON, KML, GPX, CSV), see `satfuse export`.",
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

    register_simulate(sub)


def cmd_inspect(args: argparse.Namespace) -> int:
    from sequences.commands import inspect_path

    inspect_path(args.drive, args.sidecars, args.out)
    return 0


def cmd_sensors(args: argparse.Namespace) -> int:
    from sequences.commands import write_sensor_sidecars

    write_sensor_sidecars(
        args.drive,
        gps=args.gps,
        odometry=args.odometry,
        crossview=args.crossview,
        seed=args.seed,
        out=args.out,
    )
    return 0


def cmd_export_drive(args: argparse.Namespace) -> int:
    from sequences.commands import export_split_drive

    export_split_drive(
        args.data,
        args.split,
        args.out,
        nominal_speed_mps=args.nominal_speed,
        overwrite=args.overwrite,
    )
    return 0


def register_simulate(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="synthetic town + drive (KITTI raw layout), or a training-pair data set (--dataset)",
        description=(
            "Without --dataset: one town, its satellite mosaic and one drive under OUT "
            "(OUT/<date>/<date>_drive_0001_sync). With --dataset: several towns and drives plus "
            "train/val/test1/test2 split files under OUT (resumable)."
        ),
    )
    p.add_argument(
        "--out", required=True, help="output folder (KITTI root, or the data set folder)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--frames", type=int, default=None, help="frames of the drive (per drive with --dataset)"
    )
    p.add_argument(
        "--config",
        default=None,
        help="preset in configs/synth (urban, suburban, dataset) or a YAML file",
    )
    p.add_argument("--dataset", action="store_true", help="write a training-pair data set")
    p.add_argument("--towns", type=int, default=None, help="(--dataset) number of towns")
    p.add_argument(
        "--unseen-towns", type=int, default=None, help="(--dataset) towns kept for test2"
    )
    p.add_argument("--drives-per-town", type=int, default=None, help="(--dataset)")
    p.add_argument("--workers", type=int, default=None, help="(--dataset) processes")
    p.add_argument("--town-size", type=float, nargs=2, metavar=("EAST_M", "NORTH_M"), default=None)
    p.add_argument("--width", type=int, default=None, help="ground image width, px")
    p.add_argument("--height", type=int, default=None, help="ground image height, px")
    p.add_argument(
        "--camera-height", type=float, default=None, help="camera height above ground, m"
    )
    p.add_argument("--panorama", action="store_true", help="equirectangular north-aligned camera")
    p.add_argument("--m-per-px", type=float, default=None, help="world raster resolution, m/px")
    p.add_argument("--sat-m-per-px", type=float, default=None, help="mosaic resolution, m/px")
    p.add_argument(
        "--off-nadir",
        type=float,
        nargs=2,
        default=None,
        metavar=("MIN_DEG", "MAX_DEG"),
        help="satellite off-nadir angle range (tall buildings lean)",
    )
    p.add_argument(
        "--noise",
        type=float,
        nargs=3,
        default=None,
        metavar=("LON_M", "LAT_M", "YAW_DEG"),
        help="(--dataset) half-widths of the prior noise",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing drive")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_simulate)


def _merge(data: dict, path: tuple[str, ...], value) -> None:
    if value is None:
        return
    d = data
    for k in path[:-1]:
        d = d.setdefault(k, {})
    d[path[-1]] = value


def _camera_overrides(data: dict, args) -> None:
    _merge(data, ("camera", "width_px"), args.width)
    _merge(data, ("camera", "height_px"), args.height)
    _merge(data, ("camera", "camera_height_m"), args.camera_height)
    if args.panorama:
        _merge(data, ("camera", "model"), "panorama")
    _merge(data, ("satellite", "m_per_px"), args.sat_m_per_px)
    if args.off_nadir is not None:
        _merge(data, ("satellite", "off_nadir_deg"), list(args.off_nadir))


def build_simulate_config(args):
    """The validated SimulateConfig: preset (default urban) plus command-line overrides."""
    import yaml

    from sequences.config import parse_config
    from sequences.synth.config import SimulateConfig, resolve_synth_preset

    path = resolve_synth_preset(args.config or "urban")
    data = yaml.safe_load(path.read_text()) or {}
    _camera_overrides(data, args)
    _merge(data, ("town", "m_per_px"), args.m_per_px)
    if args.town_size is not None:
        _merge(data, ("town", "size_m"), list(args.town_size))
    _merge(data, ("drive", "frames"), args.frames)
    return parse_config(data, SimulateConfig, source=str(path))


def build_dataset_config(args):
    """The validated DatasetConfig: preset (default dataset) plus command-line overrides."""
    import yaml

    from sequences.config import parse_config
    from sequences.synth.config import DatasetConfig, resolve_synth_preset

    path = resolve_synth_preset(args.config or "dataset")
    data = yaml.safe_load(path.read_text()) or {}
    _camera_overrides(data, args)
    _merge(data, ("towns",), args.towns)
    _merge(data, ("unseen_towns",), args.unseen_towns)
    _merge(data, ("drives_per_town",), args.drives_per_town)
    _merge(data, ("frames_per_drive",), args.frames)
    _merge(data, ("workers",), args.workers)
    if args.town_size is not None:
        _merge(data, ("town_size_m",), list(args.town_size))
    if args.noise is not None:
        data["noise_lon_m"], data["noise_lat_m"], data["noise_yaw_deg"] = args.noise
    if args.m_per_px is not None:
        raise ConfigError("--m-per-px sets one town's raster; for data sets edit the style presets")
    return parse_config(data, DatasetConfig, source=str(path))


def cmd_simulate(args: argparse.Namespace) -> int:
    if args.dataset:
        from sequences.synth.dataset_writer import write_dataset  # OpenCV

        cfg = build_dataset_config(args)
        out = write_dataset(args.out, cfg, args.seed, show_progress=not args.no_progress)
        print(out)
        return 0
    from sequences.synth.simulate import simulate_drive  # OpenCV

    cfg = build_simulate_config(args)
    path = simulate_drive(
        args.out, cfg, args.seed, overwrite=args.overwrite, show_progress=not args.no_progress
    )
    print(path)
    return 0
