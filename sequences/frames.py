"""Frames and units: the one module that owns satfuse's conventions. Everyone imports it.

World frame
    Local ENU in metres, x east, y north, z up, about a :class:`Datum` (lat0, lon0, alt0):
    the drive's first ground-truth (OXTS) fix where the drive has one, else its first GPS
    fix. Geodetic <-> ENU goes through pymap3d (WGS-84). Files exchanged between stages
    carry geodetic positions, so no reader has to guess another's datum.

Planar pose
    An array ``(..., 3)`` of ``(x_m, y_m, yaw_rad)`` in the world frame; yaw counter-clockwise
    from east (the KITTI OXTS convention), wrapped to (-pi, pi]. Composition follows SE(2):
    ``compose(T_w_a, T_a_b) = T_w_b``; ``between(T_w_a, T_w_b) = T_a_b``.

Vehicle (body) frame
    x forward, y left. Errors split into longitudinal (along the true heading) and lateral
    (to the left of it).

Camera
    Pinhole K (KITTI P_rect_02) or equirectangular panorama; camera axes x right, y down,
    z forward; mounted ``camera_height_m`` above the ground plane (KITTI 1.65 m).

Satellite raster
    North-up: column -> east, row -> south (see :mod:`sequences.satmap`).

Network query patch
    A patch is cut around a prior pose ``T_w_prior`` and rotated so that the prior heading
    points up (row decreasing). The network returns the offset ``T_prior_cam`` (metres
    forward/left, radians counter-clockwise); the absolute pose is
    ``compose(T_w_prior, T_prior_cam)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from .errors import InputError

__all__ = [
    "Datum",
    "between",
    "camera_to_vehicle",
    "compose",
    "cov_world_to_body",
    "enu_to_geodetic",
    "geodetic_to_enu",
    "heading_local_to_datum",
    "inverse",
    "lateral_longitudinal",
    "planar_poses_to_geodetic",
    "poses_between_datums",
    "rigid_fit_2d",
    "rigid_fit_2d_yaw",
    "rot2",
    "transform_points",
    "validate_latlon",
    "wrap_angle",
]


@dataclass(frozen=True)
class Datum:
    """Origin of a local ENU world frame (degrees, degrees, metres above the WGS-84 ellipsoid)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.lat_deg) and -90.0 <= self.lat_deg <= 90.0):
            raise ValueError(f"datum latitude {self.lat_deg} outside [-90, 90]")
        if not (np.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"datum longitude {self.lon_deg} outside [-180, 180]")
        if not np.isfinite(self.alt_m):
            raise ValueError("datum altitude is not finite")

    def as_comment(self) -> str:
        """The first comment line of a TUM file: ``# datum LAT LON ALT``."""
        return f"# datum {self.lat_deg:.10f} {self.lon_deg:.10f} {self.alt_m:.4f}"


def validate_latlon(lat_deg: np.ndarray, lon_deg: np.ndarray, path, first_line: int = 1) -> None:
    """Raise :class:`InputError` on the first NaN or out-of-range latitude/longitude.

    ``first_line`` is the file line of element 0 (rows are assumed one per line).
    """
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    bad_lat = ~(np.isfinite(lat) & (np.abs(lat) <= 90.0))
    bad_lon = ~(np.isfinite(lon) & (np.abs(lon) <= 180.0))
    if bad_lat.any():
        i = int(np.argmax(bad_lat))
        raise InputError(
            path, f"latitude {lat.flat[i]} is NaN or outside [-90, 90]", first_line + i
        )
    if bad_lon.any():
        i = int(np.argmax(bad_lon))
        raise InputError(
            path, f"longitude {lon.flat[i]} is NaN or outside [-180, 180]", first_line + i
        )


def geodetic_to_enu(lat_deg, lon_deg, alt_m, datum: Datum) -> np.ndarray:
    """Geodetic (WGS-84) to local ENU about ``datum``. Returns ``(..., 3)`` metres."""
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, dtype=float),
        np.asarray(lon_deg, dtype=float),
        np.asarray(alt_m, dtype=float),
        datum.lat_deg,
        datum.lon_deg,
        datum.alt_m,
    )
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1)


def enu_to_geodetic(e_m, n_m, u_m, datum: Datum) -> np.ndarray:
    """Local ENU about ``datum`` to geodetic. Returns ``(..., 3)`` of (lat_deg, lon_deg, alt_m)."""
    lat, lon, alt = pymap3d.enu2geodetic(
        np.asarray(e_m, dtype=float),
        np.asarray(n_m, dtype=float),
        np.asarray(u_m, dtype=float),
        datum.lat_deg,
        datum.lon_deg,
        datum.alt_m,
    )
    return np.stack(np.broadcast_arrays(lat, lon, alt), axis=-1)


def _R_ecef_from_enu(lat_deg, lon_deg) -> np.ndarray:
    """Columns: the east, north, up unit vectors at (lat, lon) in ECEF. Shape (..., 3, 3)."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(lat)
    east = np.stack([-so, co, zero], axis=-1)
    north = np.stack([-sl * co, -sl * so, cl], axis=-1)
    up = np.stack([cl * co, cl * so, sl], axis=-1)
    return np.stack([east, north, up], axis=-1)


def heading_local_to_datum(yaw_rad, lat_deg, lon_deg, datum: Datum, inverse: bool = False):
    """Re-express a heading measured in the local ENU at (lat, lon) in the datum's ENU.

    The local east axis turns against the datum's by about ``dlon * sin(lat)`` (meridian
    convergence: 0.01 deg per km at KITTI's latitude); this applies the exact rotation.
    ``inverse=True`` maps a datum-frame heading back to the local one.
    """
    yaw = np.asarray(yaw_rad, dtype=float)
    R_loc = _R_ecef_from_enu(lat_deg, lon_deg)
    R_dat = _R_ecef_from_enu(datum.lat_deg, datum.lon_deg)
    R = np.swapaxes(R_dat, -1, -2) @ R_loc  # local ENU -> datum ENU
    if inverse:
        R = np.swapaxes(R, -1, -2)
    h = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    g = np.einsum("...ij,...j->...i", R, h)
    return np.arctan2(g[..., 1], g[..., 0])


def wrap_angle(angle_rad):
    """Wrap angles to (-pi, pi]."""
    a = np.asarray(angle_rad, dtype=float)
    wrapped = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def rot2(yaw_rad) -> np.ndarray:
    """2-D rotation matrices ``(..., 2, 2)`` for counter-clockwise angles."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def compose(T_a_b, T_b_c) -> np.ndarray:
    """SE(2) composition: ``T_a_c = T_a_b * T_b_c`` on ``(..., 3)`` pose arrays."""
    a = np.asarray(T_a_b, dtype=float)
    b = np.asarray(T_b_c, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(T_a_b) -> np.ndarray:
    """SE(2) inverse: ``T_b_a``."""
    a = np.asarray(T_a_b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def between(T_w_a, T_w_b) -> np.ndarray:
    """Relative pose ``T_a_b = inverse(T_w_a) * T_w_b``."""
    return compose(inverse(T_w_a), T_w_b)


def transform_points(T_a_b, p_b) -> np.ndarray:
    """Map points ``(..., 2)`` from frame b to frame a."""
    T = np.asarray(T_a_b, dtype=float)
    p = np.asarray(p_b, dtype=float)
    R = rot2(T[..., 2])
    return np.einsum("...ij,...j->...i", R, p) + T[..., :2]


def lateral_longitudinal(est_xy, true_pose) -> tuple[np.ndarray, np.ndarray]:
    """Split position errors into the true vehicle frame.

    Returns ``(lateral_m, longitudinal_m)``: signed error to the left of and along the
    true heading.
    """
    d = np.asarray(est_xy, dtype=float)[..., :2] - np.asarray(true_pose, dtype=float)[..., :2]
    yaw = np.asarray(true_pose, dtype=float)[..., 2]
    c, s = np.cos(yaw), np.sin(yaw)
    longitudinal = c * d[..., 0] + s * d[..., 1]
    lateral = -s * d[..., 0] + c * d[..., 1]
    return lateral, longitudinal


def cov_world_to_body(cov_world, yaw_rad) -> np.ndarray:
    """Rotate a world-frame (x, y, yaw) covariance into the pose's own frame: R^T S R.

    GTSAM's PriorFactorPose2 measures its error in the pose's tangent space (body frame),
    so a world-frame covariance must be rotated before it becomes a noise model.
    """
    S = np.asarray(cov_world, dtype=float)
    if np.ndim(yaw_rad) == 0 and S.shape == (3, 3):
        # One row (a graph builds one factor per row): plain floats, no broadcasting.
        c, s = math.cos(float(yaw_rad)), math.sin(float(yaw_rad))
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return R.T @ S @ R
    R = np.zeros(S.shape[:-2] + (3, 3))
    R[..., :2, :2] = rot2(np.asarray(yaw_rad, dtype=float))
    R[..., 2, 2] = 1.0
    return np.swapaxes(R, -1, -2) @ S @ R


def planar_poses_to_geodetic(poses_enu, datum: Datum) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 3)`` planar poses in ENU about ``datum`` -> geodetic ``(N, 3)`` (lat, lon, alt; on
    the datum's plane, height 0) and each heading in its own local ENU (not wrapped): the
    inverse of what :func:`sequences.kitti_raw.oxts_poses_enu` reads."""
    p = np.asarray(poses_enu, dtype=float).reshape(-1, 3)
    lla = enu_to_geodetic(p[:, 0], p[:, 1], np.zeros(p.shape[0]), datum)
    return lla, heading_local_to_datum(p[:, 2], lla[:, 0], lla[:, 1], datum, inverse=True)


def camera_to_vehicle(T_w_cam, cov_cam, T_veh_cam):
    """``T_w_veh = T_w_cam * inverse(T_veh_cam)`` and the covariance moved with it.

    ``T_w_cam`` is ``(..., 3)``; ``cov_cam`` (world (x, y, yaw) axes, ``(..., 3, 3)``) may be
    None. With ``T_cam_veh = (a, b, c)``: ``p_veh = p_cam + R(yaw_cam) (a, b)``, so
    ``d p_veh / d yaw_cam = R'(yaw_cam) (a, b)`` fills the Jacobian's third column.
    """
    T_w_cam = np.asarray(T_w_cam, dtype=float)
    T_cam_veh = inverse(T_veh_cam)
    T_w_veh = compose(T_w_cam, T_cam_veh)
    if cov_cam is None:
        return T_w_veh, None
    yaw = T_w_cam[..., 2]
    a, b = float(T_cam_veh[0]), float(T_cam_veh[1])
    J = np.broadcast_to(np.eye(3), yaw.shape + (3, 3)).copy()
    J[..., 0, 2] = -np.sin(yaw) * a - np.cos(yaw) * b
    J[..., 1, 2] = np.cos(yaw) * a - np.sin(yaw) * b
    return T_w_veh, J @ np.asarray(cov_cam, dtype=float) @ np.swapaxes(J, -1, -2)


def rigid_fit_2d_yaw(src_xy, dst_xy, weights=None) -> tuple[float, np.ndarray]:
    """Weighted least-squares rigid fit ``dst ~ R(yaw) src + t`` (Umeyama 1991 without
    scale): ``(yaw_rad, t (2,))`` minimising ``sum_i w_i |dst_i - (R src_i + t)|^2``.

    The rotation is the closed-form maximiser of ``tr(R H)`` over proper rotations,
    ``yaw = atan2(H01 - H10, H00 + H11)`` (``H`` the weighted cross-covariance), which
    equals the reflection-corrected SVD answer. ``weights`` default 1; no checks here
    (:func:`rigid_fit_2d` checks its input). The differentiable, batched torch version
    is :func:`flownet.procrustes.weighted_procrustes_2d`.
    """
    src = np.asarray(src_xy, dtype=float)[:, :2]
    dst = np.asarray(dst_xy, dtype=float)[:, :2]
    w = np.ones(src.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    mu_s = (w[:, None] * src).sum(0)
    mu_d = (w[:, None] * dst).sum(0)
    H = ((src - mu_s) * w[:, None]).T @ (dst - mu_d)
    yaw = float(np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1]))
    return yaw, mu_d - rot2(yaw) @ mu_s


def rigid_fit_2d(src_xy, dst_xy) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares rotation R and translation t with ``dst ~ R src + t``
    (:func:`rigid_fit_2d_yaw`), with its input checked.

    Returns ``(R (2, 2), t (2,), rms_residual_m)``. Raises ValueError on fewer than two
    distinct points. Used to compare two ground-truth systems, never to score a method
    (satfuse's metrics are unaligned on purpose).
    """
    a = np.asarray(src_xy, dtype=float)[:, :2]
    b = np.asarray(dst_xy, dtype=float)[:, :2]
    if a.shape != b.shape or a.shape[0] < 2:
        raise ValueError("rigid_fit_2d needs two equally long sets of at least two points")
    if np.linalg.matrix_rank((a - a.mean(0)).T @ (b - b.mean(0))) < 1:
        raise ValueError("rigid_fit_2d: points are degenerate")
    yaw, t = rigid_fit_2d_yaw(a, b)
    R = rot2(yaw)
    res = b - (a @ R.T + t)
    return R, t, float(np.sqrt(np.mean(np.sum(res**2, axis=1))))


def poses_between_datums(poses, src: Datum, dst: Datum) -> np.ndarray:
    """Re-express planar ENU poses ``(..., 3)`` about ``src`` in the ENU frame of ``dst``.

    Positions go through geodetic coordinates; headings through the fixed rotation
    between the two tangent planes.
    """
    p = np.asarray(poses, dtype=float)
    if src == dst:
        return p.copy()
    lla = enu_to_geodetic(p[..., 0], p[..., 1], np.zeros_like(p[..., 0]), src)
    en = geodetic_to_enu(lla[..., 0], lla[..., 1], lla[..., 2], dst)
    yaw = heading_local_to_datum(p[..., 2], src.lat_deg, src.lon_deg, dst)
    return np.stack([en[..., 0], en[..., 1], wrap_angle(yaw)], axis=-1)
