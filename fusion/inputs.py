"""A drive's sidecars turned into time-aligned measurements on its camera frames.

Frames are the drive's camera frames (its ``t_s``). Every row that cannot be used is left
out and counted with its reason in a :class:`DropLog` (duplicate or unordered times, rows
outside the drive's span, non-positive-definite covariances, GPS jumps, fixes too far from
any frame); dropouts are reported. What cannot be survived (no frames, nothing that fixes
the trajectory in the world) raises one :class:`sequences.errors.InputError` line.

Conventions: world = ENU about the drive's datum; ``odo_T[i]`` is ``T_i_{i+1}`` in frame
i's body frame (x forward, y left); covariances of odometry are in that body frame, those
of cross-view rows in the world (east, north, yaw) frame, as crossview.csv stores them.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sequences.errors import InputError
from sequences.frames import (
    Datum,
    between,
    compose,
    geodetic_to_enu,
    heading_local_to_datum,
    inverse,
    rot2,
    wrap_angle,
)
from sequences.kitti_raw import open_drive
from sequences.sidecars import read_crossview_csv, read_gps_csv, read_odometry_csv

from .config import SCORE_RATIO_CLIP, FusionConfig, OdometryConfig


@dataclass
class DropLog:
    """Counts of rows left out (or events reported), keyed by (source, reason)."""

    counts: Counter = field(default_factory=Counter)

    def add(self, source: str, reason: str, n: int = 1) -> None:
        if n > 0:
            self.counts[(source, reason)] += int(n)

    def lines(self) -> list[str]:
        return [f"{src}: {n} {reason}" for (src, reason), n in sorted(self.counts.items())]

    def as_dict(self) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for (src, reason), n in sorted(self.counts.items()):
            out.setdefault(src, {})[reason] = n
        return out


@dataclass
class Measurements:
    """Everything the graphs consume, aligned to the camera frames ``t_s`` (N,)."""

    t_s: np.ndarray
    datum: Datum
    odo_T: np.ndarray  # (N-1, 3) T_i_{i+1}, body frame
    odo_cov: np.ndarray  # (N-1, 3, 3) body frame
    odo_bridged: np.ndarray  # (N-1,) bool: interval had no odometry, bridged
    gps_t: np.ndarray  # (M,)
    gps_xy: np.ndarray  # (M, 2) ENU metres
    gps_sigma_m: np.ndarray  # (M,) per-axis total sigma (white + bias)
    gps_frame: np.ndarray  # (M,) int: frame the fix is attached to
    gps_delta: np.ndarray  # (M, 3) T_frame_fix: odometry-predicted motion frame -> fix time
    cv_frame: np.ndarray  # (K,) int
    cv_pose: np.ndarray  # (K, 3) world
    cv_cov: np.ndarray  # (K, 3, 3) world (east, north, yaw)
    cv_score: np.ndarray  # (K,)
    truth: np.ndarray | None = None  # (N, 3) ground truth where the drive has it
    drops: DropLog = field(default_factory=DropLog)
    name: str = ""
    drive_path: Path | None = None

    @property
    def n_frames(self) -> int:
        return int(self.t_s.shape[0])

    def without_crossview(self) -> Measurements:
        e3 = np.zeros((0, 3))
        return _replace(
            self,
            cv_frame=np.zeros(0, int),
            cv_pose=e3,
            cv_cov=np.zeros((0, 3, 3)),
            cv_score=np.zeros(0),
        )

    def up_to(self, t_s: float) -> Measurements:
        """What an online method has received by time ``t_s``: the frames up to it, their
        odometry, cross-view rows and the fixes whose own time is not later."""
        n = max(1, int(np.searchsorted(self.t_s, t_s + 1e-9, side="right")))
        g = (self.gps_frame < n) & (self.gps_t <= t_s + 1e-9)
        c = self.cv_frame < n
        return _replace(
            self,
            t_s=self.t_s[:n],
            odo_T=self.odo_T[: n - 1],
            odo_cov=self.odo_cov[: n - 1],
            odo_bridged=self.odo_bridged[: n - 1],
            gps_t=self.gps_t[g],
            gps_xy=self.gps_xy[g],
            gps_sigma_m=self.gps_sigma_m[g],
            gps_frame=self.gps_frame[g],
            gps_delta=self.gps_delta[g],
            cv_frame=self.cv_frame[c],
            cv_pose=self.cv_pose[c],
            cv_cov=self.cv_cov[c],
            cv_score=self.cv_score[c],
            truth=None if self.truth is None else self.truth[:n],
        )

    def without_gps(self) -> Measurements:
        return _replace(
            self,
            gps_t=np.zeros(0),
            gps_xy=np.zeros((0, 2)),
            gps_sigma_m=np.zeros(0),
            gps_frame=np.zeros(0, int),
            gps_delta=np.zeros((0, 3)),
        )


def _replace(m: Measurements, **kw) -> Measurements:
    return replace(m, **kw)


# ----------------------------------------------------------------------------- time cleaning


def clean_times(
    t: np.ndarray, span: tuple[float, float], source: str, drops: DropLog, margin_s: float = 0.0
) -> np.ndarray:
    """Indices of rows to keep, in time order: unordered rows sorted, duplicates and rows
    outside ``span`` (widened by ``margin_s``) left out and counted."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return np.zeros(0, int)
    n_unordered = int(np.sum(np.diff(t) < 0))
    drops.add(source, "rows out of time order (sorted)", n_unordered)
    order = np.argsort(t, kind="stable")
    ts = t[order]
    dup = np.concatenate([[False], np.diff(ts) <= 0.0])
    drops.add(source, "rows with a duplicate timestamp (first kept)", int(dup.sum()))
    inside = (ts >= span[0] - margin_s) & (ts <= span[1] + margin_s)
    drops.add(source, "rows outside the drive's time span", int((~inside & ~dup).sum()))
    return order[~dup & inside]


def nearest_frame(t_frames: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest frame index of each time and the signed offset ``t - t_frame`` (s)."""
    t_frames = np.asarray(t_frames, dtype=float)
    j = np.clip(np.searchsorted(t_frames, t), 1, max(t_frames.size - 1, 1))
    if t_frames.size == 1:
        j = np.zeros_like(j)
        return j, t - t_frames[j]
    left = j - 1
    pick = np.where(np.abs(t - t_frames[left]) <= np.abs(t_frames[j] - t), left, j)
    return pick, t - t_frames[pick]


# ----------------------------------------------------------------------------- odometry


def odometry_covariance(T: np.ndarray, cfg: OdometryConfig) -> np.ndarray:
    """Body-frame covariance ``(n, 3, 3)`` of frame-to-frame motions ``(n, 3)``: sigmas grow
    with the distance driven and (yaw) with the turn."""
    T = np.asarray(T, dtype=float).reshape(-1, 3)
    d = np.hypot(T[:, 0], T[:, 1])
    turn = np.abs(T[:, 2])
    s_long = cfg.sigma_long_m[0] + cfg.sigma_long_m[1] * d
    s_lat = cfg.sigma_lat_m[0] + cfg.sigma_lat_m[1] * d
    a, b, c = cfg.sigma_yaw_rad
    s_yaw = a + b * d + c * turn
    cov = np.zeros((T.shape[0], 3, 3))
    cov[:, 0, 0] = s_long**2
    cov[:, 1, 1] = s_lat**2
    cov[:, 2, 2] = s_yaw**2
    return cov


def _bridge(T: np.ndarray, cov: np.ndarray, valid: np.ndarray, dt: np.ndarray, cfg: OdometryConfig):
    """Fill intervals without odometry with the nearest valid motion (scaled to the interval's
    duration) and a covariance that grows with the gap, so the chain stays connected."""
    if valid.all():
        return T, cov
    if not valid.any():
        raise InputError(
            "odometry", "no frame interval has odometry: the graph has no motion model"
        )
    idx = np.flatnonzero(valid)
    for i in np.flatnonzero(~valid):
        k = idx[np.argmin(np.abs(idx - i))]
        rate = T[k] / max(dt[k], 1e-6)
        T[i] = rate * dt[i]
        cov[i] = np.diag(
            [
                (cfg.bridge_sigma_mps * dt[i]) ** 2,
                (cfg.bridge_sigma_mps * dt[i]) ** 2,
                (cfg.bridge_sigma_yaw_radps * dt[i]) ** 2,
            ]
        )
    return T, cov


def odometry_from_rows(
    t_frames: np.ndarray, t_odo, speed_mps, yaw_rate_radps, cfg: OdometryConfig, drops: DropLog
):
    """Integrate speed and yaw rate (linear between samples, midpoint rule) between frame times.

    Returns ``(T (N-1, 3), cov (N-1, 3, 3), bridged (N-1,))``.
    """
    tf = np.asarray(t_frames, dtype=float)
    keep = clean_times(t_odo, (tf[0], tf[-1]), "odometry", drops, margin_s=cfg.max_sample_gap_s)
    to = np.asarray(t_odo, dtype=float)[keep]
    v = np.asarray(speed_mps, dtype=float)[keep]
    w = np.asarray(yaw_rate_radps, dtype=float)[keep]
    n = tf.size
    if to.size < 2:
        raise InputError("odometry", f"only {to.size} usable odometry rows")
    # One fine grid holding every frame and sample time; integrate once, then cut per frame.
    grid = np.union1d(tf, to[(to > tf[0]) & (to < tf[-1])])
    vg = np.interp(grid, to, v)
    wg = np.interp(grid, to, w)
    dtg = np.diff(grid)
    vm = 0.5 * (vg[1:] + vg[:-1])
    wm = 0.5 * (wg[1:] + wg[:-1])
    yaw = np.concatenate([[0.0], np.cumsum(wm * dtg)])
    yaw_mid = yaw[:-1] + 0.5 * wm * dtg
    x = np.concatenate([[0.0], np.cumsum(vm * dtg * np.cos(yaw_mid))])
    y = np.concatenate([[0.0], np.cumsum(vm * dtg * np.sin(yaw_mid))])
    fi = np.searchsorted(grid, tf)
    P = np.column_stack([x[fi], y[fi], wrap_angle(yaw[fi])])
    T = between(P[:-1], P[1:])
    cov = odometry_covariance(T, cfg)
    # An interval is covered when samples bracket it with no gap longer than max_sample_gap_s.
    ts = np.concatenate([[-np.inf], to, [np.inf]])
    gap_end = np.diff(ts)  # gap following sample k-1
    lo = np.searchsorted(ts, tf[:-1], side="right") - 1  # last sample <= t_i
    hi = np.searchsorted(ts, tf[1:], side="left")  # first sample >= t_{i+1}
    valid = np.ones(n - 1, bool)
    for i in range(n - 1):  # short loop over frames; each slice is a handful of samples
        valid[i] = gap_end[lo[i] : hi[i]].max(initial=0.0) <= cfg.max_sample_gap_s
    drops.add("odometry", "frame intervals without odometry (bridged)", int((~valid).sum()))
    T, cov = _bridge(T, cov, valid, np.diff(tf), cfg)
    return T, cov, ~valid


def odometry_from_vo(
    t_frames: np.ndarray, planar_vo: np.ndarray, cfg: OdometryConfig, drops: DropLog
):
    """Frame-to-frame motion from visual-odometry poses; row k pairs with frame k.

    The sensor's motion is moved to the vehicle frame with ``cfg.T_body_sensor`` (a camera
    ahead of the reference point swings wider in turns): ``T_body = L T_sensor L^-1``.
    """
    tf = np.asarray(t_frames, dtype=float)
    n = tf.size
    P = np.asarray(planar_vo, dtype=float)
    if P.shape[0] > n:
        drops.add("vo", "poses beyond the drive's last frame", P.shape[0] - n)
        P = P[:n]
    T = np.zeros((n - 1, 3))
    valid = np.zeros(n - 1, bool)
    m = P.shape[0] - 1
    if m > 0:
        T_s = between(P[:-1], P[1:])
        L = np.asarray(cfg.T_body_sensor, dtype=float)
        T[:m] = compose(compose(np.broadcast_to(L, T_s.shape), T_s), inverse(L))
        valid[:m] = True
    cov = odometry_covariance(T, cfg)
    drops.add("vo", "frame intervals after the last pose (bridged)", int((~valid).sum()))
    T, cov = _bridge(T, cov, valid, np.diff(tf), cfg)
    return T, cov, ~valid


# ----------------------------------------------------------------------------- GPS


def interpolate_motion(odo_T: np.ndarray, t_frames: np.ndarray, frame: np.ndarray, t: np.ndarray):
    """Motion ``T_frame_t`` from each frame to a nearby time, linear along the odometry."""
    tf = np.asarray(t_frames, dtype=float)
    n = tf.size
    out = np.zeros((len(t), 3))
    for k, (i, tk) in enumerate(zip(frame, t, strict=True)):
        if n < 2:
            break
        if tk >= tf[i]:
            j = min(i, n - 2)
            frac = (tk - tf[j]) / (tf[j + 1] - tf[j])
            part = odo_T[j] * frac
            out[k] = part if j == i else between(odo_T[j], part)
        else:
            j = max(i - 1, 0)
            frac = (tk - tf[j]) / (tf[j + 1] - tf[j])
            out[k] = between(odo_T[j], odo_T[j] * frac)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def gps_measurements(
    fixes, datum: Datum, t_frames: np.ndarray, odo_T: np.ndarray, cfg: FusionConfig, drops: DropLog
):
    """GPS fixes -> (t, xy, sigma, frame, delta) after cleaning; jumps and far fixes left out."""
    tf = np.asarray(t_frames, dtype=float)
    g = cfg.gps
    keep = clean_times(fixes.t_s, (tf[0], tf[-1]), "gps", drops, margin_s=g.attach_max_dt_s)
    t = np.asarray(fixes.t_s, dtype=float)[keep]
    enu = geodetic_to_enu(fixes.lat_deg[keep], fixes.lon_deg[keep], fixes.alt_m[keep], datum)
    xy = enu[:, :2]
    sig = np.asarray(fixes.sigma_h_m, dtype=float)[keep]
    sig = np.where(np.isfinite(sig), sig, g.default_sigma_m) * g.sigma_scale
    # Jumps: a fix implying an impossible speed against both neighbours is a spike.
    if t.size >= 3:
        v = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.maximum(np.diff(t), 1e-3)
        slack = 6.0 * sig[1:] / np.maximum(np.diff(t), 1e-3)
        fast = v > g.max_speed_mps + slack
        spike = np.zeros(t.size, bool)
        spike[1:-1] = fast[:-1] & fast[1:]
        spike[0] = fast[0] and t.size > 1 and not fast[1]
        spike[-1] = fast[-1] and not fast[-2]
        drops.add("gps", f"jumps (implied speed above {g.max_speed_mps:g} m/s)", int(spike.sum()))
        t, xy, sig = t[~spike], xy[~spike], sig[~spike]
    if t.size >= 2:
        gaps = np.diff(t)
        long_gaps = gaps > g.dropout_gap_s
        if long_gaps.any():
            drops.add(
                "gps",
                f"dropouts longer than {g.dropout_gap_s:g} s (reported; "
                f"{gaps[long_gaps].sum():.0f} s without fixes)",
                int(long_gaps.sum()),
            )
    frame, dt = nearest_frame(tf, t)
    near = np.abs(dt) <= g.attach_max_dt_s
    drops.add(
        "gps", f"fixes farther than {g.attach_max_dt_s:g} s from any frame", int((~near).sum())
    )
    t, xy, sig, frame = t[near], xy[near], sig[near], frame[near]
    delta = interpolate_motion(odo_T, tf, frame, t)
    return t, xy, sig, frame, delta


# ----------------------------------------------------------------------------- cross-view


def crossview_graph_cov(
    cov_world: np.ndarray, cfg: FusionConfig, yaw_rad, score=None
) -> np.ndarray:
    """The covariance ``(..., 3, 3)`` (world frame) a cross-view result gets on its way into
    a graph: per axis in the vehicle frame of the row's heading ``yaw_rad`` (...,), the
    variance ``cov_scale * claimed ** cov_power * (score / score_ref) ** -score_power`` with
    the claim's correlation coefficients times ``claim_correlation``, and a floor, so a file
    row and a live network result weigh alike. ``score`` (...,) is needed where a
    ``score_power`` is not 0."""
    c = cfg.crossview
    floor = np.array([c.min_sigma_m, c.min_sigma_m, c.min_sigma_yaw_rad]) ** 2
    cov = np.asarray(cov_world, dtype=float)
    s, p, q = c.cov_scale_body(), c.cov_power_body(), c.score_power_body()
    if np.any(q != 0.0):
        if score is None:
            raise ValueError("crossview.score_power needs each row's score")
        score_term = relative_score(score, c.score_ref)[..., None] ** -q  # (..., 3)
    else:
        score_term = np.ones(3)
    if np.all(p == 1.0) and c.claim_correlation == 1.0 and np.all(q == 0.0):
        if np.all(s == s[0]):
            return cov * s[0] + np.diag(floor)
        return inflate_vehicle_axes(cov, yaw_rad, s) + np.diag(floor)

    def modelled(body: np.ndarray) -> np.ndarray:
        var = np.maximum(np.diagonal(body, axis1=-2, axis2=-1), 0.0)  # (..., 3)
        sd_claim = np.sqrt(var)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = body / (sd_claim[..., :, None] * sd_claim[..., None, :])
        rho = np.where(np.isfinite(rho), rho * c.claim_correlation, 0.0)
        idx = np.arange(3)
        rho[..., idx, idx] = 1.0
        sd = np.sqrt(s * var**p * score_term)
        return rho * sd[..., :, None] * sd[..., None, :]

    return _in_vehicle_frame(cov, yaw_rad, modelled) + np.diag(floor)


def relative_score(score, score_ref: float) -> np.ndarray:
    """``score / score_ref`` within [1 / SCORE_RATIO_CLIP, SCORE_RATIO_CLIP]: the ratio the
    score term of a row's variance takes (``crossview.score_power``)."""
    ratio = np.asarray(score, dtype=float) / score_ref
    return np.clip(ratio, 1.0 / SCORE_RATIO_CLIP, SCORE_RATIO_CLIP)


def inflate_vehicle_axes(cov_world: np.ndarray, yaw_rad, var_factors) -> np.ndarray:
    """World-frame covariances ``(..., 3, 3)`` with the variance of each axis of the vehicle
    frame of heading ``yaw_rad`` (...,) (longitudinal, lateral, yaw) multiplied by
    ``var_factors`` (3,): turned into that frame, its rows and columns scaled by the
    square roots, and turned back."""
    sd = np.sqrt(np.broadcast_to(np.asarray(var_factors, dtype=float), (3,)))
    return _in_vehicle_frame(cov_world, yaw_rad, lambda body: body * np.outer(sd, sd))


def _in_vehicle_frame(cov_world: np.ndarray, yaw_rad, change) -> np.ndarray:
    """``change`` (a function of ``(..., 3, 3)`` arrays) applied to world-frame covariances
    turned into the vehicle frame of heading ``yaw_rad`` (...,), and the result turned back."""
    R = np.zeros(np.shape(yaw_rad) + (3, 3))
    R[..., :2, :2] = rot2(np.asarray(yaw_rad, dtype=float))
    R[..., 2, 2] = 1.0
    body = np.swapaxes(R, -1, -2) @ np.asarray(cov_world, dtype=float) @ R
    return R @ change(body) @ np.swapaxes(R, -1, -2)


def crossview_measurements(
    rows, datum: Datum, t_frames: np.ndarray, cfg: FusionConfig, drops: DropLog
):
    """crossview.csv rows -> (frame, pose_world, cov_world, score) after cleaning."""
    tf = np.asarray(t_frames, dtype=float)
    c = cfg.crossview
    keep = clean_times(rows.t_s, (tf[0], tf[-1]), "crossview", drops, c.frame_match_max_dt_s)
    t = np.asarray(rows.t_s, dtype=float)[keep]
    lat, lon = np.asarray(rows.lat_deg)[keep], np.asarray(rows.lon_deg)[keep]
    enu = geodetic_to_enu(lat, lon, np.full(t.shape, datum.alt_m), datum)
    yaw_local = np.asarray(rows.yaw_rad, dtype=float)[keep]
    yaw = wrap_angle(heading_local_to_datum(yaw_local, lat, lon, datum))
    cov = np.asarray(rows.cov_enyaw, dtype=float)[keep].copy()
    # The local east/north axes turn against the datum's (meridian convergence): rotate.
    R = np.zeros(cov.shape)
    R[:, :2, :2] = rot2(wrap_angle(yaw - yaw_local))
    R[:, 2, 2] = 1.0
    cov = R @ cov @ np.swapaxes(R, 1, 2)
    score = np.asarray(rows.score, dtype=float)[keep]
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    finite = np.isfinite(cov).all(axis=(1, 2))
    eig = np.full((cov.shape[0], 3), -1.0)
    if finite.any():
        eig[finite] = np.linalg.eigvalsh(cov[finite])
    pd = finite & (eig.min(axis=1) > 0.0)
    drops.add("crossview", "rows with a covariance that is not positive definite", int((~pd).sum()))
    low = pd & (score < c.min_score)
    drops.add("crossview", f"rows scored below {c.min_score:g}", int(low.sum()))
    ok = pd & ~low
    frame, dt = nearest_frame(tf, t[ok])
    near = np.abs(dt) <= c.frame_match_max_dt_s
    drops.add(
        "crossview",
        f"rows farther than {c.frame_match_max_dt_s:g} s from any frame",
        int((~near).sum()),
    )
    frame = frame[near]
    sel = np.flatnonzero(ok)[near]
    first = np.concatenate([[True], np.diff(frame) != 0]) if frame.size else np.zeros(0, bool)
    drops.add("crossview", "second rows for the same frame (first kept)", int((~first).sum()))
    frame, sel = frame[first], sel[first]
    pose = np.column_stack([enu[sel, 0], enu[sel, 1], yaw[sel]])
    cov = crossview_graph_cov(cov[sel], cfg, pose[:, 2], score[sel])
    return frame, pose, cov, score[sel]


# ----------------------------------------------------------------------------- loading a drive

#: The sidecar of cross-view rows for offline smoothing only (``satfuse localize
#: --prior-heading smoothed``: each frame's query heading from the whole drive's
#: GPS/odometry smoother, so the first seconds have rows too). The offline methods of
#: ``compare`` and ``smooth`` take it where it lies beside crossview.csv; the online ones
#: never do, as its rows depend on frames after their own.
OFFLINE_CROSSVIEW_CSV = "crossview_offline.csv"


def offline_crossview_file(drive_path: str | Path, sidecar_dir: str | Path | None) -> Path | None:
    """``crossview_offline.csv`` of the sidecar folder (default the drive) where it exists,
    else None."""
    path = Path(sidecar_dir if sidecar_dir is not None else drive_path) / OFFLINE_CROSSVIEW_CSV
    return path if path.is_file() else None


def load_measurements(
    drive_path: str | Path,
    cfg: FusionConfig,
    *,
    sidecar_dir: str | Path | None = None,
    gps: str | Path | None = None,
    odometry: str | Path | None = None,
    vo: str | Path | None = None,
    crossview: str | Path | None = None,
    use_gps: bool = True,
    use_crossview: bool = True,
) -> Measurements:
    """Open a drive and its sidecars (from ``sidecar_dir``, default the drive folder).

    Explicit paths override the sidecar folder; ``vo`` (a KITTI-format pose file whose
    rows pair with the drive's first frames) replaces odometry.csv.
    """
    drive = open_drive(drive_path)
    side = Path(sidecar_dir) if sidecar_dir is not None else drive.path
    drops = DropLog()
    tf = drive.t_s
    if tf.size < 2:
        raise InputError(drive.path, "a drive needs at least two frames to fuse")

    gps_path = Path(gps) if gps else side / "gps.csv"
    fixes = read_gps_csv(gps_path) if (use_gps and gps_path.is_file()) else None
    if gps and not gps_path.is_file():
        raise InputError(gps_path, "GPS file is missing")
    datum = drive.datum
    if datum is None:
        if fixes is None or len(fixes) == 0:
            raise InputError(drive.path, "no ground truth and no GPS: no datum for the world frame")
        datum = Datum(float(fixes.lat_deg[0]), float(fixes.lon_deg[0]), float(fixes.alt_m[0]))

    if vo is not None:
        from sequences.kitti_odometry import planar_from_camera_poses, read_kitti_poses

        planar = planar_from_camera_poses(read_kitti_poses(vo))
        odo_T, odo_cov, bridged = odometry_from_vo(tf, planar, cfg.odometry, drops)
    else:
        odo_path = Path(odometry) if odometry else side / "odometry.csv"
        if not odo_path.is_file():
            raise InputError(
                odo_path, "no odometry: give odometry.csv or a visual-odometry pose file"
            )
        rows = read_odometry_csv(odo_path)
        odo_T, odo_cov, bridged = odometry_from_rows(
            tf, rows.t_s, rows.speed_mps, rows.yaw_rate_radps, cfg.odometry, drops
        )

    if fixes is not None:
        gps_t, gps_xy, gps_sig, gps_frame, gps_delta = gps_measurements(
            fixes, datum, tf, odo_T, cfg, drops
        )
    else:
        gps_t, gps_xy, gps_sig = np.zeros(0), np.zeros((0, 2)), np.zeros(0)
        gps_frame, gps_delta = np.zeros(0, int), np.zeros((0, 3))

    cv_path = Path(crossview) if crossview else side / "crossview.csv"
    if crossview and not cv_path.is_file():
        raise InputError(cv_path, "cross-view file is missing")
    if use_crossview and cv_path.is_file():
        cv_frame, cv_pose, cv_cov, cv_score = crossview_measurements(
            read_crossview_csv(cv_path), datum, tf, cfg, drops
        )
    else:
        cv_frame, cv_pose = np.zeros(0, int), np.zeros((0, 3))
        cv_cov, cv_score = np.zeros((0, 3, 3)), np.zeros(0)

    truth = drive.poses_enu(datum) if drive.has_ground_truth else None
    return Measurements(
        t_s=tf,
        datum=datum,
        odo_T=odo_T,
        odo_cov=odo_cov,
        odo_bridged=bridged,
        gps_t=gps_t,
        gps_xy=gps_xy,
        gps_sigma_m=gps_sig,
        gps_frame=gps_frame,
        gps_delta=gps_delta,
        cv_frame=cv_frame,
        cv_pose=cv_pose,
        cv_cov=cv_cov,
        cv_score=cv_score,
        truth=truth,
        drops=drops,
        name=drive.name,
        drive_path=drive.path,
    )
