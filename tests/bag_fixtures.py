"""Helpers for the tests' ROS bags (messages and writer: :mod:`sequences.rosbag_synth`)."""

from __future__ import annotations

from pathlib import Path

from sequences.rosbag_synth import GPS_T, NS, ODOM_T, Msgs, write_bag

T0_NS = 1_700_000_000 * NS  # 2023-11-14 22:13:20 UTC


def bag_path(folder: Path, storage: str, name: str = "recording") -> Path:
    """A ROS 1 bag is a file ``NAME.bag``, a ROS 2 bag a folder."""
    return folder / (f"{name}.bag" if storage == "rosbag1" else name)


def sidecar_bag(path: Path, storage: str, gps, odometry) -> Path:
    """A bag of NavSatFix and Odometry messages made from a drive's sidecars
    (``GpsFixes`` and ``OdometryRows``), stamped at their times, in time order."""
    m = Msgs(storage)
    msgs = []
    for t, lat, lon, alt, s in zip(
        gps.t_s, gps.lat_deg, gps.lon_deg, gps.alt_m, gps.sigma_h_m, strict=True
    ):
        t_ns = int(round(t * 1e6)) * 1000
        msgs.append((t_ns, "/fix", GPS_T, m.navsatfix(t_ns, lat, lon, alt, var_e=s**2, var_n=s**2)))
    for t, v, w in zip(odometry.t_s, odometry.speed_mps, odometry.yaw_rate_radps, strict=True):
        t_ns = int(round(t * 1e6)) * 1000
        msgs.append((t_ns, "/odom", ODOM_T, m.odometry(t_ns, v, w)))
    msgs.sort(key=lambda r: r[0])
    return write_bag(path, storage, [(topic, typ, t, msg) for t, topic, typ, msg in msgs])
