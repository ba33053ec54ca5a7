"""Small ROS bags written with rosbags' own writers: GPS, odometry, IMU and camera messages.

:class:`Msgs` builds messages of one typestore (ROS 1 or ROS 2 field names) and
:func:`write_bag` writes them to a ROS 1 bag or a ROS 2 bag (sqlite3 or mcap storage). The
tests read such bags back; :func:`bench_import` times :func:`sequences.rosbag_import.import_bag`
on a bag of ten minutes of GPS (10 Hz), odometry (50 Hz) and IMU (100 Hz) (``satfuse
bench``'s ``bags`` section).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

NS = 1_000_000_000
#: storage name -> what ``write_bag`` writes
STORAGES = ("rosbag1", "sqlite3", "mcap")


def typestore(storage: str):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if storage == "rosbag1" else Stores.ROS2_HUMBLE)


def write_bag(path: Path, storage: str, messages) -> Path:
    """Write ``messages`` (``(topic, msgtype, log_time_ns, message)``, in that order) to a
    ROS 1 bag (``storage`` "rosbag1") or a ROS 2 bag with sqlite3 or mcap storage."""
    store = typestore(storage)
    if storage == "rosbag1":
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    conns = {}
    with writer:
        for topic, msgtype, t_ns, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], int(t_ns), serialize(msg, msgtype))
    return path


class Msgs:
    """Message constructors of one typestore (ROS 1 or ROS 2 field names)."""

    def __init__(self, storage: str):
        self.store = typestore(storage)
        self.ros1 = storage == "rosbag1"
        self.T = self.store.types

    def header(self, t_ns: int, frame: str = "base_link", seq: int = 0):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=int(t_ns // NS), nanosec=int(t_ns % NS))
        H = self.T["std_msgs/msg/Header"]
        return (
            H(seq=seq, stamp=stamp, frame_id=frame) if self.ros1 else H(stamp=stamp, frame_id=frame)
        )

    def vec3(self, x=0.0, y=0.0, z=0.0):
        return self.T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    def navsatfix(self, t_ns, lat, lon, alt, status=0, var_e=4.0, var_n=4.0, cov_type=2):
        st = self.T["sensor_msgs/msg/NavSatStatus"](status=int(status), service=1)
        cov = np.zeros(9)
        cov[0], cov[4], cov[8] = var_e, var_n, 9.0
        return self.T["sensor_msgs/msg/NavSatFix"](
            header=self.header(t_ns, "gps"),
            status=st,
            latitude=float(lat),
            longitude=float(lon),
            altitude=float(alt),
            position_covariance=cov,
            position_covariance_type=int(cov_type),
        )

    def twist(self, v, w):
        return self.T["geometry_msgs/msg/Twist"](linear=self.vec3(v), angular=self.vec3(0, 0, w))

    def odometry(self, t_ns, v, w):
        T = self.T
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        )
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=self.twist(v, w), covariance=np.zeros(36)
        )
        return T["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, "odom"), child_frame_id="base_link", pose=pose, twist=twist
        )

    def twist_stamped(self, t_ns, v, w):
        return self.T["geometry_msgs/msg/TwistStamped"](
            header=self.header(t_ns), twist=self.twist(v, w)
        )

    def imu(self, t_ns, wz):
        T = self.T
        return T["sensor_msgs/msg/Imu"](
            header=self.header(t_ns, "imu"),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.zeros(9),
            angular_velocity=self.vec3(0.01, -0.02, wz),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=self.vec3(0.0, 0.0, 9.81),
            linear_acceleration_covariance=np.zeros(9),
        )

    def image(self, t_ns, rgb: np.ndarray, encoding: str = "rgb8"):
        h, w = rgb.shape[:2]
        data = rgb[:, :, ::-1] if encoding == "bgr8" else rgb
        return self.T["sensor_msgs/msg/Image"](
            header=self.header(t_ns, "camera"),
            height=h,
            width=w,
            encoding=encoding,
            is_bigendian=0,
            step=w * 3,
            data=np.ascontiguousarray(data).reshape(-1),
        )

    def compressed_png(self, t_ns, rgb: np.ndarray):
        import cv2

        ok, buf = cv2.imencode(".png", rgb[:, :, ::-1])
        assert ok
        return self.T["sensor_msgs/msg/CompressedImage"](
            header=self.header(t_ns, "camera"), format="png", data=buf.reshape(-1)
        )

    def camera_info(self, t_ns, w, h, K: np.ndarray, D=(0.0, 0.0, 0.0, 0.0, 0.0)):
        P = np.column_stack([K, np.zeros(3)]).reshape(-1)
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        arrays = dict(
            zip(
                names,
                (np.asarray(D, float), K.reshape(-1), np.eye(3).reshape(-1), P),
                strict=True,
            )
        )
        return self.T["sensor_msgs/msg/CameraInfo"](
            header=self.header(t_ns, "camera"),
            height=h,
            width=w,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **arrays,
        )


GPS_T = "sensor_msgs/msg/NavSatFix"
ODOM_T = "nav_msgs/msg/Odometry"
TWIST_T = "geometry_msgs/msg/TwistStamped"
IMU_T = "sensor_msgs/msg/Imu"
IMAGE_T = "sensor_msgs/msg/Image"
COMPRESSED_T = "sensor_msgs/msg/CompressedImage"
INFO_T = "sensor_msgs/msg/CameraInfo"


def drive_messages(
    storage: str,
    duration_s: float,
    t0_ns: int = 1_700_000_000 * NS,
    gps_hz: int = 10,
    odom_hz: int = 50,
    imu_hz: int = 100,
):
    """A drive's messages in log-time order: NavSatFix on ``/fix``, Odometry on ``/odom``,
    Imu on ``/imu/data`` at the given rates (each a divisor of ``imu_hz``), a vehicle at
    8 m/s on a gentle curve."""
    m = Msgs(storage)
    out = []
    for k in range(int(duration_s * imu_hz)):
        t = t0_ns + k * NS // imu_hz
        wz = 0.02 * np.sin(k / (20.0 * imu_hz))
        out.append(("/imu/data", IMU_T, t, m.imu(t, wz)))
        if k % (imu_hz // odom_hz) == 0:
            out.append(("/odom", ODOM_T, t + 1000, m.odometry(t + 1000, 8.0, wz)))
        if k % (imu_hz // gps_hz) == 0:
            lat = 48.1 + 8.0 * k / imu_hz / 111_000.0
            out.append(("/fix", GPS_T, t + 2000, m.navsatfix(t + 2000, lat, 11.5, 500.0)))
    return out


def bench_import(quick: bool = False) -> dict:
    """Seconds to import a bag of ten minutes (one with ``quick``) of GPS, odometry and IMU
    (``--imu``), as a ROS 1 bag and a ROS 2 mcap bag; the target is under 30 s for ten
    minutes."""
    from .rosbag_import import import_bag

    duration_s = 60.0 if quick else 600.0
    out: dict = {"bag_duration_s": duration_s, "rates_hz": {"gps": 10, "odometry": 50, "imu": 100}}
    with tempfile.TemporaryDirectory() as tmp:
        for storage in ("rosbag1", "mcap"):
            msgs = drive_messages(storage, duration_s)
            bag = Path(tmp) / ("b.bag" if storage == "rosbag1" else "b_mcap")
            write_bag(bag, storage, msgs)
            t0 = time.perf_counter()
            s = import_bag(bag, Path(tmp) / f"drive_{storage}", imu="/imu/data")
            dt = time.perf_counter() - t0
            out[storage] = {
                "messages": len(msgs),
                "import_s": round(dt, 2),
                "messages_per_s": round(len(msgs) / dt),
                "frames": s.frames,
            }
    out["target_s_per_10_min"] = 30.0
    return out
