"""Offline smoothing: Levenberg-Marquardt over a whole drive, with per-frame marginals.

A Cauchy kernel is not convex: from a poor start it can settle with the good
measurements down-weighted. So a Cauchy run first converges with a Huber kernel of the
same threshold (convex) and then re-solves with Cauchy from there; the GPS links, whose
yaw row depends on the initial heading, are rebuilt from the first solution. With
``odometry.scale_calibration`` enabled, the odometry's distance scale is then taken from
the first stage's answer (:func:`fusion.calibration.batch_scale`) and the last stage runs
on the rescaled odometry (Huber, calibrate, Cauchy; a single-stage kernel runs twice).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from sequences.errors import SatfuseError
from sequences.frames import cov_world_to_body, rot2

from .adapt import adapted_rows, drive_ratio, residual_variance_factors, widened
from .calibration import batch_scale, rescale_measurements
from .config import FusionConfig
from .factors import FactorFactory, X
from .graph import build_graph, crossview_mahalanobis2, initial_estimate, poses_from_values
from .inputs import Measurements


@dataclass
class SmoothResult:
    poses: np.ndarray  # (N, 3) world
    cov_body: np.ndarray | None  # (N, 3, 3) marginal covariance in each pose's body frame
    error_initial: float
    error_final: float
    iterations: int
    optimize_s: float  # graph building + LM (excludes marginals)
    marginals_s: float
    info: dict = field(default_factory=dict)

    def cov_world(self) -> np.ndarray | None:
        """Marginal covariance (N, 3, 3) of (x, y, yaw) rotated into the world frame."""
        if self.cov_body is None:
            return None
        J = np.zeros(self.cov_body.shape)
        J[:, :2, :2] = rot2(self.poses[:, 2])
        J[:, 2, 2] = 1.0
        return J @ self.cov_body @ np.swapaxes(J, 1, 2)

    def cov_xy_world(self) -> np.ndarray | None:
        """Marginal position covariance (N, 2, 2) rotated into the world frame."""
        if self.cov_body is None:
            return None
        R = rot2(self.poses[:, 2])
        return R @ self.cov_body[:, :2, :2] @ np.swapaxes(R, 1, 2)


def _optimize(graph, values, cfg: FusionConfig):
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(cfg.solver.max_iterations)
    params.setRelativeErrorTol(cfg.solver.relative_error_tol)
    params.setAbsoluteErrorTol(cfg.solver.absolute_error_tol)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    try:
        result = opt.optimize()
    except RuntimeError as exc:  # gtsam raises IndeterminantLinearSystemException as this
        raise SatfuseError(f"the factor graph cannot be solved ({_first_line(exc)})") from None
    return result, opt.iterations()


def _first_line(exc: Exception) -> str:
    """gtsam's messages start with a blank line and name the variable on the next two."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return " ".join(lines[:2]) if lines else exc.__class__.__name__


def _crossview_d2(m: Measurements, cfg: FusionConfig, values, poses: np.ndarray) -> np.ndarray:
    """:func:`fusion.graph.crossview_mahalanobis2` (squared Mahalanobis distance of each
    cross-view row, claimed covariance, no kernel, no AR(1) weight) in one numpy pass: the
    factor-by-factor version is ~70 us a row (3.5 s of a 50,000-frame drive's marginals).
    ``poses`` (N, 3) are the estimate in ``values``. The unary factor's error is
    ``Logmap(z^-1 x)`` in the row's body frame, weighed by the claimed covariance rotated
    into that frame; a few rows are checked against the factors themselves, and on any
    disagreement (the factor changed) the factor-by-factor version is used."""
    k = m.cv_frame.size
    if k == 0:
        return np.zeros(0)
    if cfg.crossview.bias.enabled:  # about each row's offset, not its measured pose
        return crossview_mahalanobis2(m, cfg, values)
    z = np.asarray(m.cv_pose, dtype=float)
    x = np.asarray(poses, dtype=float)[m.cv_frame]
    c, s = np.cos(z[:, 2]), np.sin(z[:, 2])
    dx, dy = x[:, 0] - z[:, 0], x[:, 1] - z[:, 1]
    bx, by = c * dx + s * dy, -s * dx + c * dy  # z^-1 x: translation in z's frame
    w = np.arctan2(np.sin(x[:, 2] - z[:, 2]), np.cos(x[:, 2] - z[:, 2]))
    cw, sw = np.cos(w), np.sin(w)
    small = np.abs(w) < 1e-10
    det = np.where(small, 1.0, (cw - 1.0) ** 2 + sw**2)
    ux, uy = cw * bx + sw * by - bx, -sw * bx + cw * by - by  # R^T t - t
    g = np.where(small, 0.0, w / det)
    e = np.column_stack([np.where(small, bx, -g * uy), np.where(small, by, g * ux), w])
    cov_b = cov_world_to_body(m.cv_cov, z[:, 2])
    d2 = np.einsum("ki,ki->k", e, np.linalg.solve(cov_b, e[:, :, None])[:, :, 0])
    ff = FactorFactory(cfg)
    for j in np.unique(np.linspace(0, k - 1, 8).astype(int)):
        ref = 2.0 * ff.crossview(int(m.cv_frame[j]), z[j], m.cv_cov[j], "none").error(values)
        if not np.isclose(d2[j], ref, rtol=1e-6, atol=1e-9):
            return crossview_mahalanobis2(m, cfg, values)
    return d2


def smooth(
    m: Measurements,
    cfg: FusionConfig,
    *,
    use_gps: bool = True,
    use_crossview: bool = True,
    marginals: bool = True,
) -> SmoothResult:
    """Batch-smooth a drive. ``use_gps``/``use_crossview`` give the ablations (baselines)."""
    t0 = time.perf_counter()
    mm = m if use_crossview else m.without_crossview()
    mm = mm if use_gps else mm.without_gps()
    init = initial_estimate(mm)
    kernel = cfg.crossview.kernel
    stages = ["huber", "cauchy"] if (kernel == "cauchy" and mm.cv_frame.size) else [kernel]
    info: dict = {}
    cal = cfg.odometry.scale_calibration
    if cal.enabled and cal.batch and not mm.odo_bridged.all():
        # The odometry's scale from the first answer (fusion.calibration), then the last
        # stage on the rescaled odometry: between Huber and Cauchy, so it costs no extra
        # solve; a single-stage kernel is solved twice.
        stages = [stages[0], "calibrate", stages[-1]]
    iters = 0
    err0 = None
    graph = None
    noise_cache: dict = {}  # the cross-view rows' Gaussians, the same in every build
    for stage in stages:
        if stage == "calibrate":
            scale = batch_scale(init, mm.odo_T, mm.odo_bridged, cal)
            mm = rescale_measurements(mm, scale, cfg.odometry)
            measured = scale[~mm.odo_bridged]
            info["odometry_scale"] = {
                "min": float(measured.min()),
                "median": float(np.median(measured)),
                "max": float(measured.max()),
            }
            continue
        graph, values = build_graph(mm, cfg, init, crossview_kernel=stage, noise_cache=noise_cache)
        if err0 is None:
            err0 = graph.error(values)
        result, it = _optimize(graph, values, cfg)
        iters += it
        init = poses_from_values(result, m.n_frames)
    t1 = time.perf_counter()
    err1 = graph.error(result)
    cov = None
    if marginals:
        inliers_only = cfg.solver.marginals == "inliers" and kernel != "none"
        inlier = np.ones(mm.cv_frame.size, bool)
        if inliers_only and mm.cv_frame.size:
            # Conditioned on the kernel's decision (SolverConfig): inliers in full, the
            # outliers out.
            inlier = _crossview_d2(mm, cfg, result, init) <= cfg.solver.inlier_chi2
            info["marginal_outlier_rows"] = int((~inlier).sum())

        def marginal_covariances(meas: Measurements, cache: dict | None) -> np.ndarray:
            """Marginals of ``meas`` at the answer: the solved graph itself where it serves
            (all rows, under the kernel), else a graph of ``meas`` built for them."""
            if meas is mm and not (inliers_only and mm.cv_frame.size):
                marg_graph = graph
            else:
                marg_graph, _ = build_graph(
                    meas,
                    cfg,
                    init,
                    crossview_kernel="none" if inliers_only else stages[-1],
                    crossview_keep=inlier if inliers_only else None,
                    noise_cache=cache,
                )
            try:
                marg = gtsam.Marginals(marg_graph, result)
                return np.stack([marg.marginalCovariance(X(i)) for i in range(m.n_frames)])
            except RuntimeError as exc:
                raise SatfuseError(f"marginal covariances failed ({_first_line(exc)})") from None

        cov = marginal_covariances(mm, noise_cache)
        adapt = cfg.crossview.adapt
        if adapt.enabled and mm.cv_frame.size:  # no rows without use_crossview
            # The reported covariance at the drive's own cross-view noise level
            # (fusion.adapt); the answer stays the fitted model's.
            n_rows = int(inlier.sum())
            if n_rows >= adapt.min_rows:
                factors = residual_variance_factors(mm, init, cov, inlier)
                ratio = drive_ratio(factors, cfg)
                applied = widened(ratio)
                if np.any(applied > 1.0):
                    cov = marginal_covariances(adapted_rows(mm, applied), None)
                info["crossview_adapt"] = {
                    "rows": n_rows,
                    "residual_factors": factors.tolist(),
                    "ratio": ratio.tolist(),
                    "applied": applied.tolist(),
                }
            else:
                info["crossview_adapt"] = {"rows": n_rows, "ratio": None}
    t2 = time.perf_counter()
    return SmoothResult(
        poses=init,
        cov_body=cov,
        error_initial=float(err0),
        error_final=float(err1),
        iterations=iters,
        optimize_s=t1 - t0,
        marginals_s=t2 - t1,
        info={"stages": stages, "factors": int(graph.size()), **info},
    )
