"""Ford multi-AV in the layout of Shi et al.'s cross-view code (HighlyAccurate), used by the paper.

Layout (YujiaoShi/HighlyAccurate ``dataLoader/Ford_dataset.py`` and README; identical in the
paper's own ``dataLoader/Ford_dataset.py``, zexianghui/Learning-Dense-Flow-Field-...)::

    ROOT/<date>/V2/<LogN>/<date>-V2-<LogN>-FL/<image>.png       front-left camera, 1656 x 860
    ROOT/<date>/V2/<LogN>/SatelliteMaps_18/<s_lat>_<s_lon>.png   north-up tiles, 0.22 m/px
    ROOT/<date>/V2/<LogN>/grd_sat_quaternion_latlon.txt          training rows
    ROOT/<date>/V2/<LogN>/grd_sat_quaternion_latlon_test.txt     test rows with fixed noise
    ROOT/Calibration-V2/V2/cameraFrontLeft_body.yaml             transform.{translation,rotation}
    ROOT/Calibration-V2/V2/cameraFrontLeftIntrinsics.yaml        K: [9 numbers]

Rows (space separated; ``grd_name, q0, q1, q2, q3, g_lat, g_lon, s_lat, s_lon =
line.strip().split(' ')``, test rows add ``gt_shift_u, gt_shift_v, theta``)::

    <name>.txt q0 q1 q2 q3 g_lat g_lon s_lat s_lon [u v theta]

``<name>.txt`` names the image ``<name>.png`` in the FL folder; the tile file name is the
row's ``s_lat`` and ``s_lon`` strings joined by ``_`` (kept verbatim, not re-formatted).

Ford's convention (their comment): world x north, y east, z down (NED); yaw 0 = north,
clockwise positive. ``(q0, q1, q2, q3) = (w, x, y, z)`` rotates body to NED
(``Xw = Rw @ Xb``; their ``qvec2angle`` is the standard ZYX yaw). The camera pose in the
body: ``Xb = R_FL @ Xc + T_FL`` from ``cameraFrontLeft_body.yaml`` (quaternion x, y, z, w).
Positions of the body are ``(g_lat, g_lon)``; the tile is centred on ``(s_lat, s_lon)``.

Conversion to satfuse frames (:mod:`sequences.frames`): ENU about a datum via pymap3d;
``yaw_enu = pi/2 - yaw_ned``. The body's pixel offset from the tile centre follows their
loader exactly: the KITTI Mercator ``gps2utm`` scaled at the tile's latitude,
``du = (g_x - s_x) / 0.22`` (right = east), ``dv = -(g_y - s_y) / 0.22`` (down = south).

Protocol (HighlyAccurate; the paper trains and tests Log1 and Log2 separately,
``--train_log_start 0 --train_log_end 1`` etc.): train rows are the listed index ranges of
:data:`TRAIN_LOGS` (``lines[ind] for ind in img_inds``); test rows are all rows of the test
file of :data:`TEST_LOGS`. Noise: +-20 m lateral, +-20 m longitudinal, +-10 deg. The test
columns act on the heading-up tile centred on the body: PIL ``AFFINE (1, 0, u*S, 0, 1, v*S)``
(S = 20 m / 0.22) then ``rotate(theta * 10)``, which puts the true body ``20 v`` m ahead of
and ``20 u`` m left of the patch centre and then turns both it and the heading
counter-clockwise by ``theta * 10`` deg: ``T_prior_body = offset_from_noise((v, u, theta))``
in :mod:`sequences.highlyaccurate` terms.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .errors import InputError
from .frames import Datum, compose, geodetic_to_enu, heading_local_to_datum, wrap_angle
from .highlyaccurate import NoiseRanges, offset_from_noise
from .io import text_rows

__all__ = [
    "FORD_IMAGE_SIZE_WH",
    "FORD_M_PER_PX",
    "FORD_NOISE",
    "TEST_LOGS",
    "TRAIN_LOGS",
    "TRAIN_LOGS_IMG_INDS",
    "FordCalib",
    "FordItem",
    "FordLog",
    "FordRow",
    "open_ford_log",
    "quat_wxyz_to_rotmat",
    "read_ford_calibration",
    "read_pose_file",
    "yaw_ned_deg",
]

FORD_M_PER_PX = 0.22
FORD_IMAGE_SIZE_WH = (1656, 860)
FORD_NOISE = NoiseRanges(lon_m=20.0, lat_m=20.0, yaw_deg=10.0)
SATMAP_DIR = "SatelliteMaps_18"
DATA_FILE = "grd_sat_quaternion_latlon.txt"
DATA_FILE_TEST = "grd_sat_quaternion_latlon_test.txt"
CALIB_DIR = "Calibration-V2/V2"
FL_EXTRINSICS = "cameraFrontLeft_body.yaml"
FL_INTRINSICS = "cameraFrontLeftIntrinsics.yaml"
_EARTH_R_M = 6378137.0

# HighlyAccurate's train/test logs and training indices, in their order (Log1 .. Log6).
TRAIN_LOGS = (
    "2017-10-26/V2/Log1",
    "2017-10-26/V2/Log2",
    "2017-08-04/V2/Log3",
    "2017-10-26/V2/Log4",
    "2017-08-04/V2/Log5",
    "2017-08-04/V2/Log6",
)
TEST_LOGS = (
    "2017-08-04/V2/Log1",
    "2017-08-04/V2/Log2",
    "2017-08-04/V2/Log3",
    "2017-08-04/V2/Log4",
    "2017-10-26/V2/Log5",
    "2017-10-26/V2/Log6",
)
TRAIN_LOGS_IMG_INDS = (
    ((4500, 8500),),
    ((0, 3150), (6000, 9200), (11000, 15000)),
    ((0, 1500),),
    ((0, 7466),),
    ((0, 3200), (5300, 9900), (10500, 11130)),
    ((1000, 3500), (4500, 5000), (7000, 7857)),
)
PAPER_TEST_LOG_NUMBERS = (1, 2)


def quat_wxyz_to_rotmat(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z) (their ``qvec2rotmat``)."""
    w, x, y, z = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * y * y - 2 * z * z, 2 * x * y - 2 * w * z, 2 * z * x + 2 * w * y],
            [2 * x * y + 2 * w * z, 1 - 2 * x * x - 2 * z * z, 2 * y * z - 2 * w * x],
            [2 * z * x - 2 * w * y, 2 * y * z + 2 * w * x, 1 - 2 * x * x - 2 * y * y],
        ]
    )


def yaw_ned_deg(q) -> float:
    """Heading (deg, 0 = north, clockwise) of a body-to-NED quaternion (their ``qvec2angle``)."""
    q0, q1, q2, q3 = (float(v) for v in q)
    return float(
        np.degrees(np.arctan2(2.0 * (q3 * q0 + q1 * q2), -1.0 + 2.0 * (q0 * q0 + q1 * q1)))
    )


def _mercator_xy(lat_deg: float, lon_deg: float, lat0_deg: float) -> tuple[float, float]:
    # HighlyAccurate utils.gps2utm (the KITTI paper's Mercator, scale cos(lat0)).
    s = np.cos(np.radians(lat0_deg))
    x = s * _EARTH_R_M * np.pi * lon_deg / 180.0
    y = s * _EARTH_R_M * np.log(np.tan(np.pi * (90.0 + lat_deg) / 360.0))
    return float(x), float(y)


@dataclass(frozen=True)
class FordRow:
    """One row of a pose file. ``noise`` = (u, v, theta) fractions for test rows, else None."""

    name: str
    q_wxyz: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    sat_lat_str: str
    sat_lon_str: str
    noise: tuple[float, float, float] | None
    line: int

    @property
    def sat_lat_deg(self) -> float:
        return float(self.sat_lat_str)

    @property
    def sat_lon_deg(self) -> float:
        return float(self.sat_lon_str)

    @property
    def image_name(self) -> str:
        return self.name[:-4] + ".png" if self.name.endswith(".txt") else self.name

    @property
    def sat_name(self) -> str:
        return f"{self.sat_lat_str}_{self.sat_lon_str}.png"


def read_pose_file(path: str | Path, test: bool) -> list[FordRow]:
    """Parse ``grd_sat_quaternion_latlon[_test].txt`` (9 columns, 12 with ``test``)."""
    path = Path(path)
    want = 12 if test else 9
    rows: list[FordRow] = []
    for i, cols in text_rows(path, "pose file"):
        if len(cols) != want:
            raise InputError(
                path,
                f"expected {want} columns (name q0 q1 q2 q3 g_lat g_lon s_lat s_lon"
                f"{' u v theta' if test else ''}), found {len(cols)}",
                i,
            )
        try:
            vals = [float(c) for c in cols[1:]]
        except ValueError:
            raise InputError(path, "columns after the image name must be numbers", i) from None
        if not all(np.isfinite(vals)):
            raise InputError(path, "non-finite number", i)
        q = tuple(vals[0:4])
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise InputError(path, f"quaternion norm {np.linalg.norm(q):.4f} is not 1", i)
        lat, lon, slat, slon = vals[4:8]
        for a, b in ((lat, lon), (slat, slon)):
            if abs(a) > 90 or abs(b) > 180:
                raise InputError(path, f"latitude/longitude ({a}, {b}) out of range", i)
        noise = None
        if test:
            noise = tuple(vals[8:11])
            if max(abs(x) for x in noise) > 1.0:
                raise InputError(path, "noise fractions u v theta must lie in [-1, 1]", i)
        rows.append(FordRow(cols[0], q, lat, lon, cols[7], cols[8], noise, i))
    if not rows:
        raise InputError(path, "pose file has no rows")
    return rows


@dataclass(frozen=True)
class FordCalib:
    """Front-left camera: K at ``image_size_wh``; camera-to-body ``Xb = R_body_cam Xc + t``."""

    K: np.ndarray
    image_size_wh: tuple[int, int]
    R_body_cam: np.ndarray
    t_body_cam_m: np.ndarray

    def K_scaled(self, size_wh: tuple[int, int]) -> np.ndarray:
        K = self.K.copy()
        K[0] *= size_wh[0] / self.image_size_wh[0]
        K[1] *= size_wh[1] / self.image_size_wh[1]
        return K


def _load_yaml(path: Path) -> dict:
    if not path.is_file():
        raise InputError(path, "calibration file is missing")
    try:
        d = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(path, "not valid YAML", mark.line + 1 if mark else None) from None
    if not isinstance(d, dict):
        raise InputError(path, "calibration YAML is not a mapping")
    return d


def read_ford_calibration(root: str | Path) -> FordCalib:
    base = Path(root) / CALIB_DIR
    ex_path, in_path = base / FL_EXTRINSICS, base / FL_INTRINSICS
    ex = _load_yaml(ex_path)
    try:
        t = ex["transform"]["translation"]
        r = ex["transform"]["rotation"]
        t_bc = np.array([float(t["x"]), float(t["y"]), float(t["z"])])
        q = (float(r["w"]), float(r["x"]), float(r["y"]), float(r["z"]))
    except (KeyError, TypeError, ValueError):
        raise InputError(
            ex_path, "needs transform.translation.{x,y,z} and transform.rotation.{x,y,z,w}"
        ) from None
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise InputError(ex_path, "transform.rotation is not a unit quaternion")
    intr = _load_yaml(in_path)
    try:
        K = np.asarray(intr["K"], dtype=float).reshape(3, 3)
    except (KeyError, TypeError, ValueError):
        raise InputError(in_path, "needs K: a list of 9 numbers") from None
    return FordCalib(K, FORD_IMAGE_SIZE_WH, quat_wxyz_to_rotmat(q), t_bc)


def _expand(ranges) -> list[int]:
    return [i for a, b in ranges for i in range(a, b)]


@dataclass(frozen=True)
class FordItem:
    """A training/evaluation item, torch-free.

    ``du_px, dv_px``: the body (GPS/IMU) from the tile centre, right/down, in tile pixels;
    ``east_m, north_m`` the same in the protocol's metres (px * 0.22; their spherical
    Mercator, exact for the Web-Mercator tile; WGS-84 ground metres are 0.15 % longer east-west
    at Ford's latitude, which ``T_w_body`` (pymap3d) carries). ``T_w_body`` and
    ``T_w_cam`` are ENU about ``datum``. ``noise_frac`` is (lon, lat, yaw) for
    :func:`sequences.highlyaccurate.offset_from_noise` (test rows: their (v, u, theta)) and
    ``T_prior_body`` the true body in the query patch's frame.
    """

    index: int
    ground_path: Path
    sat_path: Path
    m_per_px: float
    du_px: float
    dv_px: float
    east_m: float
    north_m: float
    yaw_rad: float
    T_w_body: np.ndarray
    T_w_cam: np.ndarray
    noise_frac: np.ndarray | None
    T_prior_body: np.ndarray | None


class FordLog:
    """One Ford log (e.g. ``2017-08-04/V2/Log1``) read through one of its pose files."""

    def __init__(
        self,
        root: str | Path,
        log: str,
        test: bool,
        img_inds: list[int] | None = None,
        datum: Datum | None = None,
    ):
        self.root = Path(root)
        self.log = log
        self.log_dir = self.root / log
        if not self.log_dir.is_dir():
            raise InputError(self.log_dir, f"log {log} is missing")
        self.fl_dir = self.log_dir / (log.replace("/", "-") + "-FL")
        self.sat_dir = self.log_dir / SATMAP_DIR
        for d in (self.fl_dir, self.sat_dir):
            if not d.is_dir():
                raise InputError(d, f"log {log} has no {d.name}/ folder")
        self.pose_file = self.log_dir / (DATA_FILE_TEST if test else DATA_FILE)
        rows = read_pose_file(self.pose_file, test)
        if img_inds is not None:
            if img_inds and max(img_inds) >= len(rows):
                raise InputError(
                    self.pose_file,
                    f"protocol index {max(img_inds)} beyond its {len(rows)} rows",
                )
            rows = [rows[i] for i in img_inds]
        self.rows = rows
        self.calib = read_ford_calibration(self.root)
        r0 = self.rows[0]
        self.datum = datum or Datum(r0.lat_deg, r0.lon_deg, 0.0)
        self._poses: tuple[np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.rows)

    def poses_enu(self) -> tuple[np.ndarray, np.ndarray]:
        """(T_w_body, T_w_cam), each (N, 3), ENU about :attr:`datum` (computed once)."""
        if self._poses is None:
            self._poses = self._poses_enu()
        return self._poses

    def _poses_enu(self) -> tuple[np.ndarray, np.ndarray]:
        lat = np.array([r.lat_deg for r in self.rows])
        lon = np.array([r.lon_deg for r in self.rows])
        en = geodetic_to_enu(lat, lon, np.zeros_like(lat), self.datum)
        yaw_local = np.pi / 2 - np.radians([yaw_ned_deg(r.q_wxyz) for r in self.rows])
        yaw = wrap_angle(heading_local_to_datum(yaw_local, lat, lon, self.datum))
        T_w_body = np.stack([en[:, 0], en[:, 1], yaw], axis=-1)
        return T_w_body, compose(T_w_body, self.T_body_cam)

    @property
    def T_body_cam(self) -> np.ndarray:
        """The front-left camera's planar pose (forward m, left m, yaw rad) in the body frame,
        from its centre and optical axis in NED (body axes x forward, y right)."""
        p_b = self.calib.t_body_cam_m
        z_b = self.calib.R_body_cam[:, 2]
        return np.array([p_b[0], -p_b[1], np.arctan2(-z_b[1], z_b[0])])

    def item(self, index: int, noise_frac_uvt=None) -> FordItem:
        """Row ``index``; ``noise_frac_uvt`` overrides (u, v, theta) (e.g. drawn for training)."""
        r = self.rows[index]
        gx, gy = _mercator_xy(r.lat_deg, r.lon_deg, r.sat_lat_deg)
        sx, sy = _mercator_xy(r.sat_lat_deg, r.sat_lon_deg, r.sat_lat_deg)
        T_w_body, T_w_cam = self.poses_enu()
        uvt = r.noise if noise_frac_uvt is None else tuple(noise_frac_uvt)
        frac = None if uvt is None else np.array([uvt[1], uvt[0], uvt[2]], dtype=float)
        return FordItem(
            index=index,
            ground_path=self.fl_dir / r.image_name,
            sat_path=self.sat_dir / r.sat_name,
            m_per_px=FORD_M_PER_PX,
            du_px=(gx - sx) / FORD_M_PER_PX,
            dv_px=-(gy - sy) / FORD_M_PER_PX,
            east_m=gx - sx,
            north_m=gy - sy,
            yaw_rad=float(wrap_angle(np.pi / 2 - np.radians(yaw_ned_deg(r.q_wxyz)))),
            T_w_body=T_w_body[index],
            T_w_cam=T_w_cam[index],
            noise_frac=frac,
            T_prior_body=None if frac is None else offset_from_noise(frac, FORD_NOISE),
        )


def open_ford_log(root: str | Path, log_number: int, split: str, protocol: bool = True) -> FordLog:
    """Log ``log_number`` (1..6) of the protocol: ``train`` reads :data:`TRAIN_LOGS` with its
    index ranges (all rows with ``protocol=False``), ``test`` the test file of :data:`TEST_LOGS`."""
    if not 1 <= log_number <= 6:
        raise ValueError(f"Ford log number must be 1..6, got {log_number}")
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "Ford folder not found")
    if split == "train":
        inds = _expand(TRAIN_LOGS_IMG_INDS[log_number - 1]) if protocol else None
        return FordLog(root, TRAIN_LOGS[log_number - 1], test=False, img_inds=inds)
    if split == "test":
        return FordLog(root, TEST_LOGS[log_number - 1], test=True)
    raise ValueError(f"split must be train or test, got {split!r}")
