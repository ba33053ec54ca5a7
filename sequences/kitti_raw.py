"""KITTI raw drives: OXTS, timestamps, calibration and lazily loaded image_02 frames.

Layout (real KITTI and satfuse's synthetic drives share it)::

    ROOT/<date>/calib_cam_to_cam.txt
    ROOT/<date>/<date>_drive_<NNNN>_sync/image_02/data/0000000000.png ...
    ROOT/<date>/<date>_drive_<NNNN>_sync/image_02/timestamps.txt
    ROOT/<date>/<date>_drive_<NNNN>_sync/oxts/data/0000000000.txt ...
    ROOT/<date>/<date>_drive_<NNNN>_sync/oxts/timestamps.txt
    ROOT/<date>/<date>_drive_<NNNN>_sync/frames/timestamps.txt   (neither camera nor truth)

A drive with neither image_02/ nor oxts/ (a ROS bag of GPS and odometry, imported by
``sequences.rosbag_import``) takes its frames from ``frames/timestamps.txt``.

Timestamps are kept as integer nanoseconds since the Unix epoch (UTC): a float64 in
seconds keeps only about 0.2 us at 2011 epochs, so seconds are derived on demand.
"""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import InputError
from .frames import Datum, geodetic_to_enu, heading_local_to_datum, validate_latlon, wrap_angle

#: The 30 OXTS fields, in file order (KITTI devkit dataformat.txt). Field 24,
#: ``pos_accuracy``, is the position accuracy in metres although dataformat.txt calls it
#: "velocity accuracy".
OXTS_FIELDS: tuple[str, ...] = (
    "lat",
    "lon",
    "alt",
    "roll",
    "pitch",
    "yaw",
    "vn",
    "ve",
    "vf",
    "vl",
    "vu",
    "ax",
    "ay",
    "az",
    "af",
    "al",
    "au",
    "wx",
    "wy",
    "wz",
    "wf",
    "wl",
    "wu",
    "pos_accuracy",
    "vel_accuracy",
    "navstat",
    "numsats",
    "posmode",
    "velmode",
    "orimode",
)

NS_PER_S = 1_000_000_000
#: The frame clock of a drive with neither camera nor ground truth (see the module docstring).
FRAME_CLOCK_DIR = "frames"
_TS_RE = re.compile(r"^(\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2})(?:\.(\d{1,9}))?$")
_DRIVE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync$")


def parse_timestamp_ns(text: str) -> int:
    """``YYYY-MM-DD HH:MM:SS.fffffffff`` (UTC) -> integer ns since the epoch; ValueError if malformed."""
    m = _TS_RE.match(text.strip())
    if not m:
        raise ValueError(f"malformed timestamp '{text.strip()}'")
    base = dt.datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S").replace(tzinfo=dt.timezone.utc)
    frac = (m.group(2) or "").ljust(9, "0")
    return int(base.timestamp()) * NS_PER_S + int(frac or 0)


def format_timestamp_ns(t_ns: int) -> str:
    """Inverse of :func:`parse_timestamp_ns`, nanoseconds kept."""
    s, ns = divmod(int(t_ns), NS_PER_S)
    base = dt.datetime.fromtimestamp(s, tz=dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
    return f"{base}.{ns:09d}"


def read_timestamps(path: str | Path) -> np.ndarray:
    """Read a KITTI ``timestamps.txt``: int64 ns, strictly increasing, else InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "timestamps file is missing")
    out: list[int] = []
    for i, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            t = parse_timestamp_ns(line)
        except ValueError as exc:
            raise InputError(path, str(exc), i) from None
        if out and t <= out[-1]:
            kind = "duplicate" if t == out[-1] else "non-monotonic (earlier than the line before)"
            raise InputError(path, f"{kind} timestamp {line.strip()}", i)
        out.append(t)
    if not out:
        raise InputError(path, "no timestamps")
    return np.asarray(out, dtype=np.int64)


def write_timestamps(path: str | Path, t_ns: np.ndarray) -> None:
    from .io import atomic_write

    with atomic_write(path) as f:
        for t in np.asarray(t_ns, dtype=np.int64):
            f.write(format_timestamp_ns(int(t)) + "\n")


@dataclass(frozen=True)
class Oxts:
    """All 30 OXTS fields of a drive, one array of length N per field (see OXTS_FIELDS)."""

    values: np.ndarray  # (N, 30) float64, columns in OXTS_FIELDS order

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, OXTS_FIELDS.index(name)]

    def __len__(self) -> int:
        return self.values.shape[0]


def parse_oxts_line(text: str, path: Path, line: int = 1) -> np.ndarray:
    parts = text.split()
    if len(parts) != len(OXTS_FIELDS):
        raise InputError(path, f"expected {len(OXTS_FIELDS)} OXTS fields, found {len(parts)}", line)
    try:
        return np.asarray([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        bad = next(p for p in parts if not _is_float(p))
        name = OXTS_FIELDS[parts.index(bad)]
        raise InputError(path, f"non-numeric value '{bad}' in field {name}", line) from None


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _numbered_files(folder: Path, suffix: str) -> list[Path]:
    """Frame files ``0000000000<suffix>`` ... of a data folder, checked to be contiguous."""
    files = sorted(folder.glob(f"*{suffix}"))
    for i, f in enumerate(files):
        if f.stem != f"{i:010d}":
            raise InputError(
                folder, f"frame files are not numbered contiguously from 0 (at {f.name})"
            )
    return files


def read_oxts_folder(oxts_dir: str | Path) -> Oxts:
    """Read ``oxts/data/*.txt`` of a drive; every line checked (count, numbers, lat/lon range)."""
    oxts_dir = Path(oxts_dir)
    files = _numbered_files(oxts_dir / "data", ".txt")
    if not files:
        raise InputError(oxts_dir / "data", "no OXTS files")
    rows = []
    for f in files:
        text = f.read_text().strip()
        if not text:
            raise InputError(f, "empty OXTS file (truncated?)", 1)
        rows.append(parse_oxts_line(text.splitlines()[0], f, 1))
    values = np.stack(rows)
    lat, lon = values[:, 0], values[:, 1]
    bad = ~(np.isfinite(lat) & (np.abs(lat) <= 90) & np.isfinite(lon) & (np.abs(lon) <= 180))
    if bad.any():
        i = int(np.argmax(bad))
        validate_latlon(lat[i : i + 1], lon[i : i + 1], files[i], 1)
    if not np.isfinite(values[:, 2:6]).all():
        i = int(np.argmax(~np.isfinite(values[:, 2:6]).all(axis=1)))
        raise InputError(files[i], "non-finite altitude or attitude", 1)
    return Oxts(values)


def format_oxts_line(row: np.ndarray) -> str:
    """One OXTS line as KITTI writes it (14 decimals; the integer status fields as integers)."""
    vals = []
    for name, v in zip(OXTS_FIELDS, row, strict=True):
        if name in ("navstat", "numsats", "posmode", "velmode", "orimode"):
            vals.append(f"{int(round(v))}")
        else:
            vals.append(f"{v:.14f}")
    return " ".join(vals)


# ----------------------------------------------------------------------------- calibration


def read_calib_file(path: str | Path) -> dict[str, np.ndarray | str]:
    """A KITTI ``key: v v v`` calibration file; numeric values as float arrays."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "calibration file is missing")
    out: dict[str, np.ndarray | str] = {}
    for i, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        if ":" not in line:
            raise InputError(path, "expected 'key: values'", i)
        key, rest = line.split(":", 1)
        try:
            out[key.strip()] = np.asarray([float(x) for x in rest.split()], dtype=np.float64)
        except ValueError:
            out[key.strip()] = rest.strip()  # calib_time and the like
    return out


@dataclass(frozen=True)
class CameraCalib:
    """The rectified left colour camera (image_02) of a KITTI day.

    ``P_rect_02`` (3x4) projects points of the rectified camera-0 frame into image_02;
    ``K`` is its left 3x3 block; ``image_size_wh`` is ``S_rect_02``.
    """

    P_rect_02: np.ndarray
    R_rect_00: np.ndarray
    image_size_wh: tuple[int, int]

    @property
    def K(self) -> np.ndarray:
        return self.P_rect_02[:, :3].copy()

    def K_scaled(self, width: int, height: int) -> np.ndarray:
        """K for the image resized to ``width`` x ``height`` (as HighlyAccurate does)."""
        sx = width / self.image_size_wh[0]
        sy = height / self.image_size_wh[1]
        K = self.K
        K[0] *= sx
        K[1] *= sy
        return K


def read_calib_cam_to_cam(path: str | Path) -> CameraCalib:
    path = Path(path)
    c = read_calib_file(path)
    need = {"P_rect_02": 12, "R_rect_00": 9, "S_rect_02": 2}
    for key, n in need.items():
        v = c.get(key)
        if not isinstance(v, np.ndarray) or v.size != n:
            raise InputError(path, f"missing or malformed {key} (expected {n} numbers)")
    P = np.asarray(c["P_rect_02"]).reshape(3, 4)
    R = np.asarray(c["R_rect_00"]).reshape(3, 3)
    w, h = (int(round(x)) for x in np.asarray(c["S_rect_02"]))
    return CameraCalib(P_rect_02=P, R_rect_00=R, image_size_wh=(w, h))


def write_calib_cam_to_cam(path: str | Path, calib: CameraCalib, calib_time: str = "") -> None:
    """Write the keys satfuse reads (and the rectified camera-0 keys) in KITTI's format."""
    from .io import atomic_write

    def fmt(a) -> str:
        return " ".join(f"{x:.6e}" for x in np.asarray(a, dtype=float).ravel())

    w, h = calib.image_size_wh
    P0 = calib.P_rect_02.copy()
    P0[:, 3] = 0.0
    with atomic_write(path) as f:
        f.write(f"calib_time: {calib_time or 'satfuse synthetic'}\n")
        f.write(f"S_rect_00: {fmt([w, h])}\n")
        f.write(f"R_rect_00: {fmt(calib.R_rect_00)}\n")
        f.write(f"P_rect_00: {fmt(P0)}\n")
        f.write(f"S_rect_02: {fmt([w, h])}\n")
        f.write(f"R_rect_02: {fmt(np.eye(3))}\n")
        f.write(f"P_rect_02: {fmt(calib.P_rect_02)}\n")


# ----------------------------------------------------------------------------- drives


def oxts_poses_enu(oxts: Oxts, datum: Datum) -> np.ndarray:
    """Planar ground-truth poses ``(N, 3)``: ENU x, y about ``datum`` and yaw in the datum frame.

    OXTS yaw is measured in the local ENU at each fix (0 = east, counter-clockwise); it is
    re-expressed in the datum's ENU so heading and position share one frame.
    """
    enu = geodetic_to_enu(oxts["lat"], oxts["lon"], oxts["alt"], datum)
    yaw = heading_local_to_datum(oxts["yaw"], oxts["lat"], oxts["lon"], datum)
    return np.column_stack([enu[:, 0], enu[:, 1], wrap_angle(yaw)])


@dataclass(frozen=True)
class CameraRig:
    """The ground camera on the vehicle: ``T_veh_cam`` (forward m, left m, yaw rad) from the
    ground-truth (OXTS) reference point, and the camera's height above the ground plane."""

    T_veh_cam: np.ndarray
    camera_height_m: float


#: KITTI's image_02 on the OXTS unit: 1.08 m ahead, 0.26 m to the right (as HighlyAccurate
#: applies it), 1.65 m above the road.
KITTI_RIG = CameraRig(np.array([1.08, -0.26, 0.0]), 1.65)


@dataclass
class KittiDrive:
    """One drive folder. Frames are the camera frames where image_02 exists, else OXTS rows.

    Construct with :func:`open_drive`. Images load lazily through :meth:`image`.
    """

    path: Path
    date: str
    drive_id: str
    frame_times_ns: np.ndarray
    oxts: Oxts | None = None
    oxts_times_ns: np.ndarray | None = None
    image_paths: list[Path] = field(default_factory=list)
    calib_path: Path | None = None

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def n_frames(self) -> int:
        return int(self.frame_times_ns.shape[0])

    @property
    def t_s(self) -> np.ndarray:
        """Frame times as float seconds since the epoch (sub-microsecond detail is lost)."""
        return self.frame_times_ns / NS_PER_S

    @property
    def has_ground_truth(self) -> bool:
        return self.oxts is not None

    @property
    def has_images(self) -> bool:
        return bool(self.image_paths)

    @cached_property
    def calib(self) -> CameraCalib | None:
        if self.calib_path is None:
            return None
        return read_calib_cam_to_cam(self.calib_path)

    @cached_property
    def datum(self) -> Datum | None:
        """First OXTS fix; None without ground truth (then the GPS sidecar provides one)."""
        if self.oxts is None:
            return None
        o = self.oxts.values[0]
        return Datum(float(o[0]), float(o[1]), float(o[2]))

    def poses_enu(self, datum: Datum | None = None) -> np.ndarray:
        """Ground-truth planar poses ``(N, 3)`` (x_m, y_m, yaw_rad) in ENU about ``datum``."""
        if self.oxts is None:
            raise InputError(self.path, "drive has no oxts/ ground truth")
        return oxts_poses_enu(self.oxts, datum or self.datum)

    def image(self, i: int) -> np.ndarray:
        """Frame ``i`` of image_02 as an RGB uint8 array (H, W, 3); read on demand."""
        import cv2

        if not self.image_paths:
            raise InputError(self.path, "drive has no image_02 frames")
        p = self.image_paths[i]
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(p, "cannot decode image")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    @cached_property
    def rig(self) -> CameraRig:
        """Where the camera sits: from ``synthetic.json`` for satfuse drives, else KITTI's rig."""
        meta = self.path / "synthetic.json"
        if meta.is_file():
            import json

            try:
                d = json.loads(meta.read_text())
                fwd, left = (float(v) for v in d["camera_mount_forward_left_m"])
                return CameraRig(np.array([fwd, left, 0.0]), float(d["camera_height_m"]))
            except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
                raise InputError(meta, f"no usable camera mount and height ({exc})") from None
        return KITTI_RIG

    def sidecar(self, name: str) -> Path:
        """Path of a sidecar (gps.csv, odometry.csv, crossview.csv, satellite/) in the drive."""
        return self.path / name


def open_drive(path: str | Path) -> KittiDrive:
    """Open a drive folder, checking that its folders agree on the number of frames."""
    path = Path(path)
    if not path.is_dir():
        raise InputError(path, "drive folder does not exist")
    oxts_dir, img_dir, clock_dir = (
        path / "oxts",
        path / "image_02",
        path / FRAME_CLOCK_DIR,
    )
    if not (oxts_dir.is_dir() or img_dir.is_dir() or clock_dir.is_dir()):
        raise InputError(path, "not a KITTI raw drive folder (no oxts/, image_02/ or frames/)")
    m = _DRIVE_RE.match(path.name)
    date, drive_id = (m.group(1), m.group(2)) if m else (path.parent.name, path.name)

    oxts = oxts_t = None
    if oxts_dir.is_dir():
        oxts_t = read_timestamps(oxts_dir / "timestamps.txt")
        oxts = read_oxts_folder(oxts_dir)
        if len(oxts) != len(oxts_t):
            raise InputError(
                oxts_dir,
                f"frame count disagrees: {len(oxts)} files in data/ but "
                f"{len(oxts_t)} lines in timestamps.txt",
            )
    image_paths: list[Path] = []
    frame_t = oxts_t
    if img_dir.is_dir():
        img_t = read_timestamps(img_dir / "timestamps.txt")
        image_paths = _numbered_files(img_dir / "data", ".png")
        if len(image_paths) != len(img_t):
            raise InputError(
                img_dir,
                f"frame count disagrees: {len(image_paths)} images in data/ but "
                f"{len(img_t)} lines in timestamps.txt",
            )
        if oxts_t is not None and len(oxts_t) != len(img_t):
            raise InputError(
                path, f"frame count disagrees: {len(oxts_t)} OXTS frames but {len(img_t)} images"
            )
        frame_t = img_t
    if frame_t is None:  # neither truth nor camera (an imported bag): its frame clock
        frame_t = read_timestamps(clock_dir / "timestamps.txt")
    calib = path.parent / "calib_cam_to_cam.txt"
    return KittiDrive(
        path=path,
        date=date,
        drive_id=drive_id,
        frame_times_ns=frame_t,
        oxts=oxts,
        oxts_times_ns=oxts_t,
        image_paths=image_paths,
        calib_path=calib if calib.is_file() else None,
    )
