"""Baselines on the same measurements: GPS alone, cross-view single-frame alone, and an
EKF on a unicycle model (filterpy) with its Rauch-Tung-Striebel smoother.

(GPS + odometry is the factor graph without cross-view factors: ``smooth(...,
use_crossview=False)``.)

EKF state ``[x_m, y_m, yaw_rad, bias_e_m, bias_n_m]``: the pose in the world, and the
same Gauss-Markov GPS bias as the graph (so the comparison is of the estimator, not of
the model). Prediction composes the odometry motion of each frame interval (a unicycle
driven by the measured increment), process noise from the odometry covariance. Updates:
GPS fixes (position + bias, shifted along the motion to the fix's time), cross-view poses
with their claimed covariance (inflated for temporal correlation, as in the graph) and a
chi-square gate in place of a robust kernel. The RTS pass is the extended form
(Särkkä 2013, Bayesian Filtering and Smoothing, sec. 9.2): filterpy's own
``rts_smoother`` predicts with ``F x``, which is wrong for a nonlinear motion model and
knows nothing of angle wrapping, so the backward recursion is written here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from sequences.frames import compose, rot2, wrap_angle

from .config import FusionConfig
from .factors import FactorFactory
from .graph import initial_estimate
from .inputs import Measurements, inflate_vehicle_axes
from .metrics import CHI2_3DOF_999


def gps_only(m: Measurements) -> tuple[np.ndarray, np.ndarray]:
    """Fixes interpolated to the frame times (held at the ends); heading from the track.

    Returns ``(poses (N, 3), cov_xy (N, 2, 2))``; the covariance is the reported sigma.
    """
    n = m.n_frames
    out = np.full((n, 3), np.nan)
    cov = np.full((n, 2, 2), np.nan)
    if m.gps_t.size == 0:
        return out, cov
    for j in (0, 1):
        out[:, j] = np.interp(m.t_s, m.gps_t, m.gps_xy[:, j])
    s = np.interp(m.t_s, m.gps_t, m.gps_sigma_m)
    cov[:] = 0.0
    cov[:, 0, 0] = cov[:, 1, 1] = s**2
    # Course over ground from fixes a few seconds apart; held where the car stands still.
    t2 = m.t_s + 1.0
    t1 = m.t_s - 1.0
    d = np.column_stack(
        [
            np.interp(t2, m.gps_t, m.gps_xy[:, j]) - np.interp(t1, m.gps_t, m.gps_xy[:, j])
            for j in (0, 1)
        ]
    )
    moving = np.hypot(d[:, 0], d[:, 1]) > 2.0
    yaw = np.arctan2(d[:, 1], d[:, 0])
    if moving.any():
        idx = np.maximum.accumulate(np.where(moving, np.arange(n), 0))
        first = int(np.argmax(moving))
        idx[:first] = first
        out[:, 2] = yaw[idx]
    else:
        out[:, 2] = 0.0
    return out, cov


def crossview_only(m: Measurements) -> tuple[np.ndarray, np.ndarray]:
    """The single-frame estimates where they exist (NaN elsewhere) and the covariance the
    graph takes for them (N, 3, 3), world frame."""
    n = m.n_frames
    out = np.full((n, 3), np.nan)
    cov = np.full((n, 2, 2), np.nan)
    out[m.cv_frame] = m.cv_pose
    cov[m.cv_frame] = m.cv_cov[:, :2, :2]
    return out, cov


@dataclass
class EkfResult:
    filter_poses: np.ndarray  # (N, 3)
    filter_cov: np.ndarray  # (N, 3, 3) world (x, y, yaw)
    smooth_poses: np.ndarray
    smooth_cov: np.ndarray  # (N, 3, 3)
    per_frame_ms: float  # forward filter time per frame
    rejected_crossview: int

    @property
    def filter_cov_xy(self) -> np.ndarray:
        return self.filter_cov[:, :2, :2]

    @property
    def smooth_cov_xy(self) -> np.ndarray:
        return self.smooth_cov[:, :2, :2]


def _ekf_class():
    from filterpy.kalman import ExtendedKalmanFilter

    class UnicycleEKF(ExtendedKalmanFilter):
        """filterpy's EKF with the unicycle prediction ``x <- x (+) u``."""

        def predict_x(self, u=None):
            T, phi = u
            self.x[:3, 0] = compose(self.x[:3, 0], T)
            self.x[3:, 0] *= phi

    return UnicycleEKF


def _residual(a, b):
    r = np.subtract(a, b)
    if r.shape[0] == 3:
        r[2] = wrap_angle(r[2])
    return r


def run_ekf(
    m: Measurements, cfg: FusionConfig, *, use_crossview: bool = True, gate: float = CHI2_3DOF_999
) -> EkfResult:
    """Forward EKF over the frames, then the extended RTS smoother."""
    ff = FactorFactory(cfg)
    n = m.n_frames
    bias_on = cfg.gps.bias.enabled
    tau = cfg.gps.bias.tau_s
    s_w, s_b = ff.split_sigma(m.gps_sigma_m) if m.gps_t.size else (np.zeros(0), np.zeros(0))
    if not bias_on:
        s_w = np.asarray(m.gps_sigma_m, dtype=float)
    sb0 = float(np.median(s_b)) if s_b.size else 1.0
    x0 = initial_estimate(m)[0]
    kf = _ekf_class()(dim_x=5, dim_z=3)
    kf.x = np.array([[x0[0]], [x0[1]], [x0[2]], [0.0], [0.0]])
    kf.P = np.diag([25.0, 25.0, 0.1, sb0**2 if bias_on else 1e-12, sb0**2 if bias_on else 1e-12])
    cv_by_frame = {int(f): k for k, f in enumerate(m.cv_frame)} if use_crossview else {}
    gaps = np.diff(m.t_s[m.cv_frame]) if m.cv_frame.size > 1 else np.zeros(0)
    infl = ff.crossview_inflation(float(np.median(gaps))) if gaps.size else np.ones(3)
    g_by_frame: dict[int, list[int]] = {}
    for k, f in enumerate(m.gps_frame):
        g_by_frame.setdefault(int(f), []).append(k)
    xf = np.zeros((n, 5))
    Pf = np.zeros((n, 5, 5))
    xp = np.zeros((n, 5))
    Pp = np.zeros((n, 5, 5))
    Fs = np.zeros((n, 5, 5))
    rejected = 0
    t0 = time.perf_counter()
    for i in range(n):
        if i > 0:
            T = m.odo_T[i - 1]
            dt = m.t_s[i] - m.t_s[i - 1]
            phi = float(np.exp(-dt / tau)) if bias_on else 0.0
            yaw = kf.x[2, 0]
            c, s = np.cos(yaw), np.sin(yaw)
            F = np.eye(5)
            F[0, 2] = -s * T[0] - c * T[1]
            F[1, 2] = c * T[0] - s * T[1]
            F[3, 3] = F[4, 4] = phi
            J = np.eye(3)
            J[:2, :2] = rot2(yaw)
            Q = np.zeros((5, 5))
            Q[:3, :3] = J @ m.odo_cov[i - 1] @ J.T
            if bias_on:
                Q[3, 3] = Q[4, 4] = sb0**2 * (1.0 - phi**2)
            kf.F, kf.Q = F, Q
            kf.predict(u=(T, phi))
            kf.x[2, 0] = wrap_angle(kf.x[2, 0])
            Fs[i] = F
        xp[i], Pp[i] = kf.x[:, 0], kf.P
        for k in g_by_frame.get(i, []):
            delta = m.gps_delta[k]

            def hx(x, delta=delta):
                p = x[:2, 0] + rot2(x[2, 0]) @ delta[:2] + (x[3:, 0] if bias_on else 0.0)
                return p.reshape(2, 1)

            def H(x, delta=delta):
                h = np.zeros((2, 5))
                h[:, :2] = np.eye(2)
                c, s = np.cos(x[2, 0]), np.sin(x[2, 0])
                h[0, 2] = -s * delta[0] - c * delta[1]
                h[1, 2] = c * delta[0] - s * delta[1]
                if bias_on:
                    h[:, 3:] = np.eye(2)
                return h

            kf.update(m.gps_xy[k].reshape(2, 1), H, hx, R=np.eye(2) * s_w[k] ** 2)
        if i in cv_by_frame:
            k = cv_by_frame[i]
            z = m.cv_pose[k].reshape(3, 1)
            # The graph's per-axis inflation, in the vehicle frame of the row; with a
            # cross-view offset (crossview.bias) its stationary spread too: the filter has no
            # state for it, so it counts as noise of each row.
            R = ff.crossview_total_cov(
                z[:, 0], inflate_vehicle_axes(m.cv_cov[k], float(z[2, 0]), infl)
            )
            Hm = np.zeros((3, 5))
            Hm[:, :3] = np.eye(3)
            r = _residual(z, kf.x[:3])
            S = Hm @ kf.P @ Hm.T + R
            if float((r.T @ np.linalg.solve(S, r)).item()) <= gate:
                kf.update(z, lambda x, H=Hm: H, lambda x: x[:3], R=R, residual=_residual)
            else:
                rejected += 1
        kf.x[2, 0] = wrap_angle(kf.x[2, 0])
        xf[i], Pf[i] = kf.x[:, 0], kf.P
    per_frame_ms = 1e3 * (time.perf_counter() - t0) / n
    # Extended RTS: x_s[i] = x_f[i] + C (x_s[i+1] - x_p[i+1]), C = P_f F^T P_p^-1.
    xs, Ps = xf.copy(), Pf.copy()
    for i in range(n - 2, -1, -1):
        F = Fs[i + 1]
        C = Pf[i] @ F.T @ np.linalg.inv(Pp[i + 1])
        d = xs[i + 1] - xp[i + 1]
        d[2] = wrap_angle(d[2])
        xs[i] = xf[i] + C @ d
        xs[i, 2] = wrap_angle(xs[i, 2])
        Ps[i] = Pf[i] + C @ (Ps[i + 1] - Pp[i + 1]) @ C.T
    return EkfResult(xf[:, :3], Pf[:, :3, :3], xs[:, :3], Ps[:, :3, :3], per_frame_ms, rejected)
