"""ROS 1 and ROS 2 bags as drives, read with rosbags (pure Python, no ROS installation).

:func:`list_bag` says what a bag holds; :func:`import_bag` writes a drive folder that every
command takes (DESIGN.md's drive contract), atomically (a finished folder or none)::

    DRIVE/gps.csv                      sensor_msgs/NavSatFix
    DRIVE/odometry.csv                 nav_msgs/Odometry or geometry_msgs/TwistStamped (+ Imu)
    DRIVE/image_02/data/*.png          sensor_msgs/Image or CompressedImage, as PNG
    DRIVE/image_02/timestamps.txt      ... the frames of the drive
    DRIVE/../calib_cam_to_cam.txt      sensor_msgs/CameraInfo (KITTI keeps it beside the drive)
    DRIVE/frames/timestamps.txt        without images: a frame clock at ``frame_rate_hz``
    DRIVE/streams/<kind>/timestamps.txt  the stamp of every message of each imported topic
    DRIVE/bag.json                     source, topics, counts, what was left out, the clock

Choices, each recorded in bag.json:

- Times are the messages' ``header.stamp`` (the sensor's time of measurement). A topic whose
  stamps do not increase (out of order, or one stamp twice) is refused. A bag whose clock
  is not UTC (stamps before 1990: a robot's time since boot, simulated time) is put on a
  nominal clock: every stamp plus ``NOMINAL_CLOCK_OFFSET_NS`` (1990-01-01T00:00:00Z), so
  ``t - offset`` is the bag's own time; one bag with both kinds of clock is refused.
- NavSatFix: fixes with ``status.status < 0`` (no fix) are left out and counted, whatever
  they hold; a fix with a status and a NaN or infinite latitude, longitude or altitude is
  refused (a receiver that claims a fix must give one). ``sigma_h`` is the per-axis
  horizontal sigma ``sqrt((var_east + var_north) / 2)`` of ``position_covariance`` (ENU);
  empty where the covariance type is unknown (0) or its variances are not positive.
- Odometry: ``speed`` is ``twist.linear.x`` (forward, in the child frame; negative when
  reversing), ``yaw_rate`` is ``twist.angular.z``; with an IMU topic the yaw rate is the
  IMU's ``angular_velocity.z`` (z up, REP 103) interpolated to the odometry's stamps, and
  odometry rows outside the IMU's time span are left out and counted.
- Datum: the first GPS fix kept (the rule every reader applies to a drive without ground
  truth). A bag without GPS gives a drive without a datum: it has frames and odometry but
  no place in the world, and the fusion commands say so in one line.
- Frames: the image stamps where an image topic is imported; otherwise a clock at
  ``frame_rate_hz`` over the odometry's span (or the GPS's, without odometry).
- Images are written as given: CameraInfo's ``P`` is taken as the rectified projection;
  non-zero distortion ``D`` is recorded and reported, not applied (rectify upstream).

Topics not named are found by message type (GPS and odometry; the camera info of a named
image topic); several of a type is refused with a line asking to name one. IMU and image
topics are imported only when named. Bad input (not a bag, an unknown topic, a topic of
the wrong type, stamps out of order, a NaN fix, values the drive's readers refuse) is one
:class:`sequences.errors.InputError` line naming the bag and the topic.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .kitti_raw import (
    FRAME_CLOCK_DIR,
    NS_PER_S,
    CameraCalib,
    format_timestamp_ns,
    write_timestamps,
)
from .sidecars import MIN_EPOCH_S, GpsFixes, OdometryRows, write_gps_csv, write_odometry_csv

__all__ = [
    "BAG_DRIVE_FILE",
    "BagTopic",
    "ImportSummary",
    "NOMINAL_CLOCK_OFFSET_NS",
    "import_bag",
    "list_bag",
    "listing_lines",
]

BAG_DRIVE_FILE = "bag.json"
BAG_DRIVE_FORMAT = "satfuse-bag-drive-1"
#: Added to the stamps of a bag whose clock is not UTC (1990-01-01T00:00:00Z in ns).
NOMINAL_CLOCK_OFFSET_NS = int(MIN_EPOCH_S) * NS_PER_S

GPS_TYPES = ("sensor_msgs/msg/NavSatFix",)
ODOM_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped")
IMU_TYPES = ("sensor_msgs/msg/Imu",)
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
#: kind -> (accepted message types, the option that names its topic)
KINDS = {
    "gps": (GPS_TYPES, "--gps"),
    "odometry": (ODOM_TYPES, "--odom"),
    "imu": (IMU_TYPES, "--imu"),
    "image": (IMAGE_TYPES, "--image"),
    "camera_info": (CAMERA_INFO_TYPES, "--camera-info"),
}


@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag: its type, message count and the span of its log times (ns)."""

    topic: str
    msgtype: str
    count: int
    start_ns: int | None
    end_ns: int | None


# ----------------------------------------------------------------------------- reading


def _open(bag: Path):
    """An opened ``rosbags.highlevel.AnyReader`` (ROS 1 .bag, or a ROS 2 folder with sqlite3
    or mcap storage); a path that is none of them is one InputError line."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    if not bag.exists():
        raise InputError(bag, "bag does not exist")
    # ROS 1 bags and ROS 2 mcap files carry their message definitions; older ROS 2 sqlite3
    # bags do not, and take the standard ones.
    store = get_typestore(Stores.ROS1_NOETIC if bag.suffix == ".bag" else Stores.LATEST)
    try:
        reader = AnyReader([bag], default_typestore=store)
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise InputError(bag, f"not a readable ROS 1 or ROS 2 bag ({_reason(exc)})") from None
    return reader


def _reason(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return text[:200] or type(exc).__name__


def _msgtype(name: str) -> str:
    """``sensor_msgs/msg/NavSatFix`` as rosbags names types (ROS 1 names lack ``/msg/``)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def list_bag(bag: str | Path, progress: bool = False) -> list[BagTopic]:
    """The topics of ``bag`` with their types, counts and time spans (log times)."""
    bag = Path(bag)
    reader = _open(bag)
    try:
        spans: dict[str, list[int]] = {}  # topic -> [first, last] log time
        for conn, t, _ in _messages(bag, reader, (), progress, "list"):
            s = spans.setdefault(conn.topic, [t, t])
            s[0], s[1] = min(s[0], t), max(s[1], t)
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        for c in reader.connections:  # a topic may come in several connections
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            types[c.topic] = _msgtype(c.msgtype)
        return [
            BagTopic(topic, types[topic], counts[topic], *spans.get(topic, (None, None)))
            for topic in sorted(types)
        ]
    finally:
        reader.close()


def listing_lines(bag: Path, topics: list[BagTopic]) -> list[str]:
    """What ``satfuse import-bag BAG --list`` prints."""
    starts = [t.start_ns for t in topics if t.start_ns is not None]
    ends = [t.end_ns for t in topics if t.end_ns is not None]
    out = [f"bag       {bag}"]
    if starts:
        out.append(
            f"span      {(max(ends) - min(starts)) / NS_PER_S:.1f} s "
            f"({_clock_text(min(starts))} to {_clock_text(max(ends))}, log times)"
        )
    w = max([5] + [len(t.topic) for t in topics])
    wt = max([4] + [len(t.msgtype) for t in topics])
    out.append(f"{'topic':<{w}}  {'type':<{wt}}  {'count':>7}  span s")
    for t in topics:
        span = (t.end_ns - t.start_ns) / NS_PER_S if t.start_ns is not None else 0.0
        out.append(f"{t.topic:<{w}}  {t.msgtype:<{wt}}  {t.count:>7}  {span:.1f}")
    return out


def _clock_text(t_ns: int) -> str:
    if t_ns < NOMINAL_CLOCK_OFFSET_NS:
        return f"{t_ns / NS_PER_S:.3f} s (not UTC)"
    return format_timestamp_ns(t_ns)[:23] + " UTC"


def _messages(bag: Path, reader, conns, progress: bool, what: str):
    """``(connection, log time, raw)`` of ``conns`` (all topics: empty) in log-time order,
    with a progress bar; a bag damaged past its index is one InputError line."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as ReaderError1
    from rosbags.rosbag2 import ReaderError as ReaderError2
    from tqdm import tqdm

    total = sum(c.msgcount for c in (conns or reader.connections))
    it = tqdm(
        reader.messages(connections=conns),
        total=total,
        desc=what,
        unit="msg",
        leave=False,
        disable=not progress,
    )
    try:
        yield from it
    except (AnyReaderError, ReaderError1, ReaderError2, OSError, ValueError) as exc:
        raise InputError(bag, f"damaged bag: {_reason(exc)}") from None
    finally:
        it.close()


# ----------------------------------------------------------------------------- topics


def _choose_topics(bag: Path, reader, named: dict[str, str | None]) -> dict[str, str]:
    """kind -> topic: each named topic checked to exist with a type of its kind; GPS and
    odometry (and the camera info of a named image) found by type where not named."""
    types: dict[str, set[str]] = {}
    for c in reader.connections:
        types.setdefault(c.topic, set()).add(_msgtype(c.msgtype))
    chosen: dict[str, str] = {}
    for kind, topic in named.items():
        accepted, flag = KINDS[kind]
        if topic is not None:
            if topic not in types:
                raise InputError(
                    bag, f"topic {topic} ({flag}) is not in the bag (topics: {_names(types)})"
                )
            bad = types[topic] - set(accepted)
            if bad:
                raise InputError(
                    bag,
                    f"topic {topic} ({flag}) is {', '.join(sorted(bad))}, "
                    f"expected {' or '.join(accepted)}",
                )
            chosen[kind] = topic
            continue
        if kind in ("imu", "image") or (kind == "camera_info" and "image" not in chosen):
            continue
        found = sorted(t for t, ts in types.items() if ts & set(accepted))
        if len(found) > 1:
            raise InputError(
                bag,
                f"{len(found)} topics of type {' or '.join(accepted)} ({', '.join(found)}): "
                f"name the one to import with {flag}",
            )
        if found:
            chosen[kind] = found[0]
    if "image" in chosen and "camera_info" not in chosen:
        raise InputError(
            bag,
            f"image topic {chosen['image']} needs a sensor_msgs/CameraInfo topic (--camera-info)",
        )
    if not {"gps", "odometry", "image"} & set(chosen):
        raise InputError(bag, "no GPS, odometry or image topic to import")
    return chosen


def _names(types: dict) -> str:
    return ", ".join(sorted(types)) or "none"


# ----------------------------------------------------------------------------- messages


def _stamp_ns(msg) -> int:
    s = msg.header.stamp
    return int(s.sec) * NS_PER_S + int(s.nanosec)


@dataclass
class _Stream:
    """What one topic gave: stamps (ns, bag clock) and per-message values."""

    topic: str
    msgtype: str
    t_ns: list[int] = field(default_factory=list)
    rows: list = field(default_factory=list)


def _gps_row(msg) -> tuple:
    cov = np.asarray(msg.position_covariance, dtype=float)
    return (
        int(msg.status.status),
        float(msg.latitude),
        float(msg.longitude),
        float(msg.altitude),
        int(msg.position_covariance_type),
        float(cov[0]),
        float(cov[4]),
    )


def _odom_row(msg) -> tuple:
    tw = msg.twist.twist if hasattr(msg, "pose") else msg.twist  # Odometry / TwistStamped
    return float(tw.linear.x), float(tw.angular.z)


def _imu_row(msg) -> tuple:
    return (float(msg.angular_velocity.z),)


def _field(msg, name: str):
    """A CameraInfo field: ROS 1 spells ``K``, ``P``, ``D``, ROS 2 ``k``, ``p``, ``d``."""
    return getattr(msg, name.lower()) if hasattr(msg, name.lower()) else getattr(msg, name)


def _camera_row(msg) -> tuple:
    return (
        int(msg.width),
        int(msg.height),
        np.asarray(_field(msg, "K"), dtype=float).reshape(3, 3),
        np.asarray(_field(msg, "P"), dtype=float).reshape(3, 4),
        np.asarray(_field(msg, "D"), dtype=float).ravel(),
    )


def _image_rgb(msg, bag: Path, topic: str, i: int) -> np.ndarray:
    """An Image or CompressedImage message as RGB uint8 (H, W, 3)."""
    import cv2

    if hasattr(msg, "format"):  # CompressedImage
        img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(bag, f"topic {topic}: message {i}: cannot decode '{msg.format}' data")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
    enc = str(msg.encoding).lower()
    if enc not in channels:
        raise InputError(
            bag,
            f"topic {topic}: message {i}: image encoding '{msg.encoding}' is not one of "
            f"{', '.join(channels)}",
        )
    h, w, c = int(msg.height), int(msg.width), channels[enc]
    data = np.frombuffer(bytes(msg.data), np.uint8)
    if int(msg.step) < w * c or data.size < h * int(msg.step):
        raise InputError(bag, f"topic {topic}: message {i}: {data.size} bytes for {w}x{h} {enc}")
    img = data[: h * int(msg.step)].reshape(h, int(msg.step))[:, : w * c].reshape(h, w, c)
    if enc == "mono8":
        return np.repeat(img, 3, axis=2)
    if enc.startswith("bgr"):
        img = img[:, :, 2::-1] if c == 3 else img[:, :, [2, 1, 0]]
    return np.ascontiguousarray(img[:, :, :3])


_ROW = {"gps": _gps_row, "odometry": _odom_row, "imu": _imu_row, "camera_info": _camera_row}


def _read_streams(bag: Path, reader, chosen: dict[str, str], image_dir: Path | None, progress):
    """Every message of the chosen topics, in one pass (images written as they come)."""
    import cv2
    from rosbags.highlevel import AnyReaderError

    kind_of = {topic: kind for kind, topic in chosen.items()}
    conns = [c for c in reader.connections if c.topic in kind_of]
    streams = {kind_of[c.topic]: _Stream(c.topic, _msgtype(c.msgtype)) for c in conns}
    for conn, _, raw in _messages(bag, reader, conns, progress, "import"):
        kind = kind_of[conn.topic]
        s = streams[kind]
        i = len(s.t_ns)
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except AnyReaderError as exc:
            raise InputError(
                bag, f"topic {s.topic}: message {i} cannot be read ({_reason(exc)})"
            ) from None
        t = _stamp_ns(msg)
        if s.t_ns and t <= s.t_ns[-1]:
            what = "twice" if t == s.t_ns[-1] else f"before the message before it ({s.t_ns[-1]} ns)"
            raise InputError(
                bag,
                f"topic {s.topic}: message {i} is stamped {t} ns, {what}: "
                "messages out of time order",
            )
        s.t_ns.append(t)
        if kind == "image":
            rgb = _image_rgb(msg, bag, s.topic, i)
            path = image_dir / f"{i:010d}.png"
            if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
                raise InputError(path, "cannot write the image")
            s.rows.append(rgb.shape[:2])
        else:
            s.rows.append(_ROW[kind](msg))
    return streams


def _clock_offset(bag: Path, streams: dict[str, _Stream]) -> int:
    """0 for a UTC clock, ``NOMINAL_CLOCK_OFFSET_NS`` for a bag clock that is not UTC."""
    utc = {k: s.t_ns[0] >= NOMINAL_CLOCK_OFFSET_NS for k, s in streams.items() if s.t_ns}
    if len(set(utc.values())) > 1:
        a = next(streams[k].topic for k, v in utc.items() if v)
        b = next(streams[k].topic for k, v in utc.items() if not v)
        raise InputError(
            bag, f"topics disagree on the clock: {a} is stamped in UTC, {b} is not (before 1990)"
        )
    return 0 if all(utc.values()) else NOMINAL_CLOCK_OFFSET_NS


# ----------------------------------------------------------------------------- conversion


def _gps_fixes(bag: Path, s: _Stream, offset_ns: int, left_out: dict) -> GpsFixes:
    a = np.asarray(s.rows, dtype=float).reshape(-1, 7)
    t_ns = np.asarray(s.t_ns, dtype=np.int64) + offset_ns
    fix = a[:, 0] >= 0
    left_out["gps: fixes without a fix (status < 0)"] = int((~fix).sum())
    bad = fix & ~np.isfinite(a[:, 1:4]).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        j = int(np.argmax(~np.isfinite(a[i, 1:4])))
        raise InputError(
            bag,
            f"topic {s.topic}: message {i} (stamp {s.t_ns[i]} ns) has a fix (status "
            f"{int(a[i, 0])}) but its {('latitude', 'longitude', 'altitude')[j]} is {a[i, 1 + j]}",
        )
    a, t_ns = a[fix], t_ns[fix]
    var = 0.5 * (a[:, 5] + a[:, 6])
    known = (a[:, 4] > 0) & np.isfinite(var) & (a[:, 5] > 0) & (a[:, 6] > 0)
    left_out["gps: fixes with an unknown or unusable covariance (sigma_h empty)"] = int(
        (~known).sum()
    )
    sigma = np.where(known, np.sqrt(np.where(known, var, 1.0)), np.nan)
    return GpsFixes(t_ns / NS_PER_S, a[:, 1], a[:, 2], a[:, 3], sigma)


def _odometry_rows(
    bag: Path, s: _Stream, imu: _Stream | None, offset_ns: int, left_out: dict
) -> OdometryRows:
    a = np.asarray(s.rows, dtype=float).reshape(-1, 2)
    t_ns = np.asarray(s.t_ns, dtype=np.int64)
    _check_finite(bag, s, a, ("linear.x", "angular.z"))
    yaw_rate = a[:, 1]
    if imu is not None:
        w = np.asarray(imu.rows, dtype=float).reshape(-1)
        _check_finite(bag, imu, w[:, None], ("angular_velocity.z",))
        ti = np.asarray(imu.t_ns, dtype=np.int64)
        inside = (t_ns >= ti[0]) & (t_ns <= ti[-1])
        left_out["odometry: rows outside the IMU's time span"] = int((~inside).sum())
        a, t_ns = a[inside], t_ns[inside]
        # Interpolate on times relative to the first IMU stamp: float64 keeps ns there.
        yaw_rate = np.interp((t_ns - ti[0]).astype(float), (ti - ti[0]).astype(float), w)
    return OdometryRows((t_ns + offset_ns) / NS_PER_S, a[:, 0], yaw_rate)


def _check_finite(bag: Path, s: _Stream, a: np.ndarray, names: tuple[str, ...]) -> None:
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        j = int(np.argmax(~np.isfinite(a[i])))
        raise InputError(
            bag, f"topic {s.topic}: message {i} (stamp {s.t_ns[i]} ns): {names[j]} is {a[i, j]}"
        )


def _camera_calib(bag: Path, info: _Stream, image: _Stream) -> tuple[CameraCalib, np.ndarray]:
    """The first CameraInfo as the drive's calibration, checked against the image size."""
    if not info.rows:
        raise InputError(bag, f"topic {info.topic}: no CameraInfo message")
    w, h, K, P, D = info.rows[0]
    sizes = {tuple(hw) for hw in image.rows}
    if sizes != {(h, w)}:
        found = ", ".join(f"{b}x{a}" for a, b in sorted(sizes))
        raise InputError(
            bag, f"topic {image.topic}: images are {found} but {info.topic} says {w}x{h}"
        )
    if not np.any(P):  # an unrectified camera's info may leave P empty: use K
        P = np.column_stack([K, np.zeros(3)])
    if not (np.isfinite(P).all() and P[0, 0] > 0 and P[1, 1] > 0):
        raise InputError(bag, f"topic {info.topic}: no usable projection (P or K)")
    return CameraCalib(P_rect_02=P, R_rect_00=np.eye(3), image_size_wh=(w, h)), D


def _frame_clock(t_ns: np.ndarray, rate_hz: float) -> np.ndarray:
    step = int(round(NS_PER_S / rate_hz))
    n = int((int(t_ns[-1]) - int(t_ns[0])) // step) + 1
    return int(t_ns[0]) + step * np.arange(n, dtype=np.int64)


# ----------------------------------------------------------------------------- import


@dataclass
class ImportSummary:
    """What an import wrote; ``lines()`` is what ``satfuse import-bag`` prints."""

    drive: Path
    topics: dict[str, str]
    rows: dict[str, int]
    frames: int
    frames_from: str
    left_out: dict[str, int]
    clock_offset_ns: int
    datum: tuple[float, float, float] | None
    notes: list[str]

    def lines(self) -> list[str]:
        out = [f"drive          {self.drive}", f"frames         {self.frames} ({self.frames_from})"]
        what = {
            "gps": "fixes in gps.csv",
            "odometry": "rows in odometry.csv",
            "imu": "yaw rates of odometry.csv",
            "image": "frames in image_02/",
            "camera_info": "frames calibrated (../calib_cam_to_cam.txt)",
        }
        for kind, topic in self.topics.items():
            out.append(f"{kind:<14} {topic}: {self.rows.get(kind, 0)} {what[kind]}")
        out += [f"left out       {k}: {n}" for k, n in self.left_out.items() if n]
        if self.clock_offset_ns:
            out.append(
                f"clock          the bag's stamps are not UTC: shifted by "
                f"{self.clock_offset_ns / NS_PER_S:.0f} s to a nominal clock (1990-01-01 + bag time)"
            )
        if self.datum is None:
            out.append("datum          none (no GPS): the drive has no place in the world")
        else:
            out.append(f"datum          {self.datum[0]:.7f} {self.datum[1]:.7f} (first GPS fix)")
        out += [f"note           {n}" for n in self.notes]
        return out


def import_bag(
    bag: str | Path,
    out: str | Path,
    *,
    gps: str | None = None,
    odom: str | None = None,
    imu: str | None = None,
    image: str | None = None,
    camera_info: str | None = None,
    frame_rate_hz: float = 10.0,
    overwrite: bool = False,
    progress: bool = False,
) -> ImportSummary:
    """Write the drive folder ``out`` from ``bag`` (see the module docstring)."""
    from .io import atomic_dir, atomic_write_bytes

    bag, out = Path(bag), Path(out)
    if not frame_rate_hz > 0:
        raise InputError(bag, f"frame rate {frame_rate_hz} Hz: must be positive")
    if out.exists() and not overwrite:
        raise InputError(out, "drive folder exists (use --overwrite)")
    named = {"gps": gps, "odometry": odom, "imu": imu, "image": image, "camera_info": camera_info}
    reader = _open(bag)
    try:
        chosen = _choose_topics(bag, reader, named)
        with atomic_dir(out, overwrite=overwrite) as tmp:
            image_dir = tmp / "image_02" / "data"
            if "image" in chosen:
                image_dir.mkdir(parents=True)
            streams = _read_streams(bag, reader, chosen, image_dir, progress)
            summary, calib = _write_drive(bag, tmp, chosen, streams, frame_rate_hz)
            summary.drive = out
            meta = _bag_meta(bag, reader, chosen, streams, summary, frame_rate_hz)
            atomic_write_bytes(tmp / BAG_DRIVE_FILE, json.dumps(meta, indent=2).encode())
            if calib is not None:
                _write_calib(out.parent / "calib_cam_to_cam.txt", calib, bag)
    finally:
        reader.close()
    return summary


def _write_drive(bag: Path, tmp: Path, chosen: dict, streams: dict, frame_rate_hz: float):
    empty = [streams[k].topic for k in chosen if not streams[k].t_ns]
    if empty:
        raise InputError(bag, f"topic {empty[0]} has no messages")
    offset = _clock_offset(bag, streams)
    left_out: dict[str, int] = {}
    rows: dict[str, int] = {}
    notes: list[str] = []
    datum = None
    if "gps" in chosen:
        fixes = _gps_fixes(bag, streams["gps"], offset, left_out)
        _checked_write(bag, streams["gps"], write_gps_csv, tmp / "gps.csv", fixes)
        rows["gps"] = len(fixes)
        if len(fixes):
            datum = (float(fixes.lat_deg[0]), float(fixes.lon_deg[0]), float(fixes.alt_m[0]))
    if "odometry" in chosen:
        odo = _odometry_rows(bag, streams["odometry"], streams.get("imu"), offset, left_out)
        _checked_write(bag, streams["odometry"], write_odometry_csv, tmp / "odometry.csv", odo)
        rows["odometry"] = len(odo)
        if "imu" in chosen:
            rows["imu"] = len(odo)
    calib = None
    if "image" in chosen:
        img = streams["image"]
        calib, D = _camera_calib(bag, streams["camera_info"], img)
        t_frames = np.asarray(img.t_ns, dtype=np.int64) + offset
        write_timestamps(tmp / "image_02" / "timestamps.txt", t_frames)
        rows["image"] = rows["camera_info"] = len(img.t_ns)
        frames_from = f"image_02 from {img.topic}"
        if np.any(D):
            notes.append(
                f"{streams['camera_info'].topic} has distortion coefficients {list(np.round(D, 6))}: "
                "images are used as given (rectify them upstream)"
            )
    else:
        clock_kind = "odometry" if "odometry" in chosen else "gps"
        t_src = np.asarray(streams[clock_kind].t_ns, dtype=np.int64) + offset
        t_frames = _frame_clock(t_src, frame_rate_hz)
        write_timestamps(tmp / FRAME_CLOCK_DIR / "timestamps.txt", t_frames)
        frames_from = f"frame clock at {frame_rate_hz:g} Hz over the {clock_kind} span"
    if t_frames.size < 2:
        raise InputError(bag, f"only {t_frames.size} frame(s): a drive needs at least two")
    for kind, s in streams.items():
        write_timestamps(
            tmp / "streams" / kind / "timestamps.txt", np.asarray(s.t_ns, np.int64) + offset
        )
    summary = ImportSummary(
        tmp, dict(chosen), rows, int(t_frames.size), frames_from, left_out, offset, datum, notes
    )
    return summary, calib


def _checked_write(bag: Path, s: _Stream, write, path: Path, rows) -> None:
    """Write a sidecar and read it back with the drive's own reader, so that a value the
    readers refuse (a speed of 300 m/s, a yaw rate in degrees) is refused here, named by
    topic, and not later."""
    from .sidecars import read_gps_csv, read_odometry_csv

    write(path, rows)
    read = read_gps_csv if path.name == "gps.csv" else read_odometry_csv
    try:
        read(path)
    except InputError as exc:
        where = f" (row {exc.line - 1} of {path.name})" if exc.line else ""
        raise InputError(bag, f"topic {s.topic}: {exc.problem}{where}") from None


def _write_calib(path: Path, calib: CameraCalib, bag: Path) -> None:
    """calib_cam_to_cam.txt beside the drive (KITTI's place); one that holds another
    camera is never overwritten."""
    from .kitti_raw import read_calib_cam_to_cam, write_calib_cam_to_cam

    if path.is_file():
        have = read_calib_cam_to_cam(path)
        same = have.image_size_wh == calib.image_size_wh and np.allclose(
            have.P_rect_02, calib.P_rect_02, rtol=1e-6
        )
        if not same:
            raise InputError(
                path, f"holds another camera's calibration than {bag.name}'s: import elsewhere"
            )
        return
    write_calib_cam_to_cam(path, calib, calib_time=f"satfuse import-bag {bag.name}")


def _bag_meta(bag: Path, reader, chosen, streams, summary: ImportSummary, rate_hz: float) -> dict:
    return {
        "format": BAG_DRIVE_FORMAT,
        "source": str(bag.resolve()),
        "storage": "rosbag2" if reader.is2 else "rosbag1",
        "topics": {
            kind: {
                "topic": topic,
                "type": streams[kind].msgtype,
                "messages": len(streams[kind].t_ns),
                "rows": summary.rows.get(kind, 0),
            }
            for kind, topic in chosen.items()
        },
        "times": "header.stamp",
        "clock_offset_ns": summary.clock_offset_ns,
        "clock_utc": summary.clock_offset_ns == 0,
        "frames": {
            "count": summary.frames,
            "from": summary.frames_from,
            "rate_hz": None if "image" in chosen else rate_hz,
        },
        "left_out": summary.left_out,
        "datum": None
        if summary.datum is None
        else dict(zip(("lat_deg", "lon_deg", "alt_m"), summary.datum, strict=True)),
        "notes": summary.notes,
    }
