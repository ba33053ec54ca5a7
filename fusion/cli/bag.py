"""``satfuse import-bag``: a ROS 1 or ROS 2 bag as a drive folder, or ``--list`` what it holds.

The handler imports :mod:`sequences.rosbag_import` (and so rosbags) only when it runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sequences.errors import ConfigError

from .fusion import _positive_float


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import-bag",
        help="a ROS 1 / ROS 2 bag (GPS, odometry, IMU, camera) as a drive folder",
        description=(
            "Reads ROS 1 .bag files and ROS 2 bag folders (sqlite3 or mcap) without ROS. "
            "Topics not named are found by message type (GPS: sensor_msgs/NavSatFix; "
            "odometry: nav_msgs/Odometry or geometry_msgs/TwistStamped); IMU and camera "
            "topics are imported when named. See docs/bags.md."
        ),
    )
    p.add_argument("bag", type=Path, help="ROS 1 .bag file or ROS 2 bag folder")
    p.add_argument("--out", type=Path, default=None, help="drive folder to write")
    p.add_argument(
        "--list", action="store_true", help="print the bag's topics, types, counts and spans"
    )
    p.add_argument("--gps", default=None, metavar="TOPIC", help="sensor_msgs/NavSatFix topic")
    p.add_argument(
        "--odom",
        default=None,
        metavar="TOPIC",
        help="nav_msgs/Odometry or geometry_msgs/TwistStamped topic (speed, yaw rate)",
    )
    p.add_argument(
        "--imu",
        default=None,
        metavar="TOPIC",
        help="sensor_msgs/Imu topic whose angular_velocity.z gives the yaw rate",
    )
    p.add_argument(
        "--image",
        default=None,
        metavar="TOPIC",
        help="sensor_msgs/Image or CompressedImage topic: the drive's image_02 frames",
    )
    p.add_argument(
        "--camera-info", default=None, metavar="TOPIC", help="sensor_msgs/CameraInfo topic"
    )
    p.add_argument(
        "--frame-rate",
        type=_positive_float,
        default=10.0,
        metavar="HZ",
        help="frames of a drive without images (default 10 Hz over the odometry's span)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing drive folder")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_import_bag)


def cmd_import_bag(args: argparse.Namespace) -> int:
    from sequences.rosbag_import import import_bag, list_bag, listing_lines

    if args.list:
        for line in listing_lines(args.bag, list_bag(args.bag, progress=not args.no_progress)):
            print(line)
        return 0
    if args.out is None:
        raise ConfigError("give --out DRIVE (the drive folder to write) or --list")
    summary = import_bag(
        args.bag,
        args.out,
        gps=args.gps,
        odom=args.odom,
        imu=args.imu,
        image=args.image,
        camera_info=args.camera_info,
        frame_rate_hz=args.frame_rate,
        overwrite=args.overwrite,
        progress=not args.no_progress,
    )
    for line in summary.lines():
        print(line)
    return 0
