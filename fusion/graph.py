"""The batch factor graph of a drive: a Pose2 ``X(i)`` per camera frame, built-in factors only.

Factors (made by :class:`fusion.factors.FactorFactory`; all gtsam built-ins, no Python
CustomFactor, whose cost grows with the graph):

- odometry: ``BetweenFactorPose2(X(i), X(i+1), T_i_{i+1})`` with a body-frame covariance
  growing with distance and turn (:func:`fusion.inputs.odometry_covariance`);
- cross-view: ``PriorFactorPose2(X(i), T_w_cam)``. GTSAM measures a prior's error in the
  tangent space at the measured pose (its body frame), so the world-frame (east, north,
  yaw) covariance of crossview.csv is rotated by ``R^T S R`` first; robust kernel none /
  Huber / Cauchy with the threshold in whitened units;
- GPS with time-correlated error (default). The error of fix k is ``b_k + w_k``: ``w_k``
  white, ``b_k`` a first-order Gauss-Markov bias. Each GPS epoch gets a variable
  ``G(k)``: a world-aligned Pose2 (yaw pinned to 0) whose translation is the
  bias-corrected position ``z_k - b_k``. Then, with built-in factors only:

  * ``PoseTranslationPrior2D(G(k), z_k)``, sigma ``s_u,k``   -> the unary term ``|b_k|^2``
  * ``BetweenFactorPose2(G(k), G(k+1), (z_{k+1} - z_k, 0))``, sigma ``s_p,k``
                                                          -> the pair term ``|b_{k+1} - b_k|^2``
  * ``BetweenFactorPose2(X(i), G(k), (delta, -yaw_i))``, sigma ``(s_w, s_w, free)``
                                                          -> the white term ``|p(t_k) - (z_k - b_k)|^2``

  where ``delta`` is the odometry-predicted motion from frame i to the fix's time (fixes
  between frames are shifted along the motion, never snapped). The white term's noise is
  isotropic, so measuring it in the vehicle frame costs exactly its world-frame value; its
  yaw row carries no information (sigma ``FREE_SIGMA_RAD``). The unary and pair sigmas
  are the exact decomposition of the AR(1) precision matrix into a chain of pair and unary
  terms: pair weight ``phi / (s^2 (1 - phi^2))``; unary weight of node k
  ``[1/(1+phi_{k-1}) - phi_k/(1+phi_k)] / s^2`` (first node ``1/(1+phi_0)``, last node
  ``1/(1+phi_{K-1})``), which is positive because ``phi_{k-1} phi_k < 1``
  (:mod:`fusion.ar1`). So the GPS
  bias is modelled exactly, and averaging many fixes cannot pretend the bias away: the
  failure that made white-noise GPS worse than no GPS.
- GPS as white noise (``gps.bias.enabled: false``): ``PoseTranslationPrior2D(X(i),
  z_k - R(yaw_i) delta)``.
- Odometry error as a Gauss-Markov process (``odometry.error_model: gauss_markov``,
  :func:`vo_chain`): the odometry's dead-reckoned pose ``V_i`` errs from the truth, after
  an alignment ``A`` (world <- odometry frame), by ``e_i`` with ``e_{i+1} = phi_i e_i +
  w_i``. The between factors above are the chain's pair terms; its unary terms are
  ``BetweenFactorPose2(A(j), X(i), V_i)`` (``A(j)^-1 X(i) = V_i``, the error in the
  frame of ``V_i``) with the weights of the same exact AR(1) decomposition as the GPS
  bias, over distance instead of time (position and yaw with their own correlation
  lengths). ``A(j)`` is one variable per segment of odometry (or one for the drive),
  expressed about the segment's first odometry pose so that its yaw turns the segment
  about a point near it; consecutive segments are linked by a between factor; a bridged
  interval (no odometry) starts a new, unlinked segment and a new chain.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from sequences.errors import SatfuseError
from sequences.frames import between, compose, inverse, rigid_fit_2d_yaw, rot2, wrap_angle

from . import ar1
from .ar1 import chain_sigmas as gps_chain_sigmas
from .ar1 import unary_weights as ar1_unary_weights
from .config import FusionConfig, OdometryGaussMarkovConfig
from .factors import FREE_SIGMA_RAD, A, C, FactorFactory, G, GpsEpoch, X
from .inputs import Measurements

__all__ = [
    "A",
    "C",
    "FREE_SIGMA_RAD",
    "FactorFactory",
    "G",
    "GpsEpoch",
    "X",
    "VoChain",
    "alignment_guess",
    "ar1_unary_weights",
    "build_graph",
    "crossview_mahalanobis2",
    "dead_reckon",
    "gps_chain_sigmas",
    "initial_estimate",
    "poses_from_values",
    "vo_chain",
    "vo_phi",
    "vo_unary_sigmas",
]


#: Largest unary sigma of the odometry chain, in stationary sigmas: a node with no weight
#: (standing still between two equally old nodes) keeps a factor that carries nothing.
VO_MAX_SIGMA_MULT = 1.0e4


def vo_unary_sigmas(
    w_pos: np.ndarray, w_yaw: np.ndarray, gm: OdometryGaussMarkovConfig
) -> np.ndarray:
    """Per-node sigmas ``(K, 3)`` (m, m, rad) of the odometry chain's unary terms."""
    w_pos = np.maximum(np.asarray(w_pos, dtype=float), VO_MAX_SIGMA_MULT**-2)
    w_yaw = np.maximum(np.asarray(w_yaw, dtype=float), VO_MAX_SIGMA_MULT**-2)
    s_pos = gm.sigma_m / np.sqrt(w_pos)
    return np.column_stack([s_pos, s_pos, gm.sigma_yaw_rad / np.sqrt(w_yaw)])


def vo_phi(d_m: np.ndarray, gm: OdometryGaussMarkovConfig) -> tuple[np.ndarray, np.ndarray]:
    """AR(1) coefficients (position, yaw) over steps of ``d_m`` metres (inf: no link)."""
    return ar1.phi(d_m, gm.correlation_m), ar1.phi(d_m, gm.correlation_yaw_m)


@dataclass
class VoChain:
    """The Gauss-Markov odometry chain of a drive (:func:`vo_chain`)."""

    V_local: np.ndarray  # (N, 3) odometry pose of each frame in its segment's frame
    segment: np.ndarray  # (N,) int: the alignment variable A(segment) of each frame
    sigma: np.ndarray  # (N, 3) unary sigmas (m, m, rad), in the frame of V_local
    links: list  # (j, T_Oj_Oj+1) for each linked pair of consecutive segments
    first: np.ndarray  # (J,) first frame of each segment


def vo_chain(odo_T: np.ndarray, bridged: np.ndarray, gm: OdometryGaussMarkovConfig) -> VoChain:
    """Unary terms of the Gauss-Markov odometry error over a drive's motions ``odo_T``."""
    odo_T = np.asarray(odo_T, dtype=float).reshape(-1, 3)
    bridged = np.asarray(bridged, dtype=bool)
    n = odo_T.shape[0] + 1
    V = dead_reckon(odo_T)
    d = np.hypot(odo_T[:, 0], odo_T[:, 1])
    d_chain = np.where(bridged, np.inf, d)  # a bridge breaks the chain (phi = 0)
    phi_p, phi_y = vo_phi(d_chain, gm)
    sigma = vo_unary_sigmas(ar1_unary_weights(phi_p), ar1_unary_weights(phi_y), gm)
    seg = np.zeros(n, dtype=int)
    first = [0]
    links = []
    since = 0.0
    for i in range(1, n):
        since += d[i - 1]
        new = bool(bridged[i - 1]) or (
            gm.alignment_segment_m is not None and since >= gm.alignment_segment_m
        )
        if new:
            if not bridged[i - 1]:
                links.append((len(first) - 1, between(V[first[-1]], V[i])))
            first.append(i)
            since = 0.0
        seg[i] = len(first) - 1
    first = np.asarray(first)
    V_local = between(V[first[seg]], V)
    return VoChain(V_local, seg, sigma, links, first)


def alignment_guess(chain: VoChain, init: np.ndarray) -> np.ndarray:
    """Initial ``A(j)`` (J, 3): each segment's odometry poses fitted rigidly to ``init``."""
    out = np.zeros((chain.first.size, 3))
    for j in range(chain.first.size):
        idx = np.flatnonzero(chain.segment == j)
        src, dst = chain.V_local[idx, :2], init[idx, :2]
        if idx.size >= 2 and np.ptp(src, axis=0).max() >= 1.0:
            theta, t = rigid_fit_2d_yaw(src, dst, np.ones(idx.size))
            out[j] = (t[0], t[1], theta)
        else:
            out[j] = compose(init[idx[0]], inverse(chain.V_local[idx[0]]))
    return out


# ----------------------------------------------------------------------------- batch graph


def dead_reckon(odo_T: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Chain the frame-to-frame motions from ``start`` (default the origin): (N, 3)."""
    odo = np.asarray(odo_T, dtype=float).reshape(-1, 3)
    x0, y0, th0 = (0.0, 0.0, 0.0) if start is None else map(float, start)
    # Headings first (a running sum), then each step turned by the heading before it:
    # the chained composition, in one pass of array operations.
    th = th0 + np.concatenate([[0.0], np.cumsum(odo[:, 2])])
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    out = np.empty((odo.shape[0] + 1, 3))
    out[:, 0] = x0 + np.concatenate([[0.0], np.cumsum(c * odo[:, 0] - s * odo[:, 1])])
    out[:, 1] = y0 + np.concatenate([[0.0], np.cumsum(s * odo[:, 0] + c * odo[:, 1])])
    out[:, 2] = wrap_angle(th)
    return out


def initial_estimate(m: Measurements) -> np.ndarray:
    """Dead reckoning fitted rigidly (robustly reweighted) to the absolute measurements.

    Raises SatfuseError when nothing absolute (GPS, cross-view) exists: the trajectory
    would then be undetermined in the world.
    """
    dr = dead_reckon(m.odo_T)
    idx = np.concatenate([m.cv_frame, m.gps_frame]).astype(int)
    if idx.size == 0:
        raise SatfuseError("no GPS and no cross-view measurement: the trajectory is not anchored")
    dst = np.concatenate([m.cv_pose[:, :2], m.gps_xy])
    sig = np.concatenate([np.sqrt(m.cv_cov[:, 0, 0] + m.cv_cov[:, 1, 1]), m.gps_sigma_m])
    src = dr[idx, :2]
    w = 1.0 / np.maximum(sig, 0.1) ** 2
    if idx.size == 1 or np.ptp(src, axis=0).max() < 1.0:
        # One anchor or no motion: translate only; heading from cross-view where known.
        theta = float(m.cv_pose[0, 2] - dr[m.cv_frame[0], 2]) if m.cv_frame.size else 0.0
        t = (w[:, None] * (dst - (rot2(theta) @ src.T).T)).sum(0) / w.sum()
    else:
        theta, t = rigid_fit_2d_yaw(src, dst, w)
        for _ in range(5):  # reweight: cross-view failures are tens of metres off
            r = np.linalg.norm(dst - ((rot2(theta) @ src.T).T + t), axis=1)
            scale = max(np.median(r) * 1.5, 0.5)
            theta, t = rigid_fit_2d_yaw(src, dst, w / (1.0 + (r / scale) ** 2))
    out = compose(np.array([t[0], t[1], theta]), dr)
    return out


def build_graph(
    m: Measurements,
    cfg: FusionConfig,
    init: np.ndarray,
    *,
    crossview_kernel=None,
    use_gps: bool = True,
    use_crossview: bool = True,
    crossview_keep: np.ndarray | None = None,
    noise_cache: dict | None = None,
):
    """The whole drive's factor graph and initial values (from the pose array ``init``).

    ``crossview_keep`` (K,) bool leaves the other cross-view rows out (their chain weights
    stay those of all rows: a row left out is one judged an outlier, not one never made).
    ``noise_cache``: a dict kept between builds of the same drive's graph (the batch's
    kernel stages and its marginals graph), where each cross-view row's Gaussian noise
    model is made once."""
    ff = FactorFactory(cfg)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    n = m.n_frames
    for i in range(n):
        values.insert(X(i), gtsam.Pose2(*map(float, init[i])))
    for i in range(n - 1):
        graph.add(ff.odometry(i, m.odo_T[i], m.odo_cov[i]))
    if cfg.odometry.error_model == "gauss_markov":
        chain = vo_chain(m.odo_T, m.odo_bridged, cfg.odometry.gauss_markov)
        for j, a in enumerate(alignment_guess(chain, init)):
            values.insert(A(j), gtsam.Pose2(*map(float, a)))
        for i in range(n):
            graph.add(ff.vo_unary(i, int(chain.segment[i]), chain.V_local[i], chain.sigma[i]))
        for j, T_link in chain.links:
            graph.add(ff.alignment_link(j, T_link))
    if use_crossview and m.cv_frame.size:
        # Cross-view errors are correlated between neighbouring frames: the exact AR(1)
        # chain (unary terms with their weights, pair terms on the change of error).
        k_u, k_p = ff.crossview_chain(m.t_s[m.cv_frame])
        keep = np.ones(m.cv_frame.size, bool) if crossview_keep is None else crossview_keep
        if cfg.crossview.bias.enabled:
            _add_crossview_bias(graph, values, ff, m, init, k_u, keep, crossview_kernel)
        for k in range(m.cv_frame.size):
            if cfg.crossview.bias.enabled:
                continue
            if keep[k]:
                gauss = None if noise_cache is None else noise_cache.get(k)
                if gauss is None:
                    gauss = ff.crossview_gaussian(m.cv_pose[k], m.cv_cov[k], k_u[k])
                    if noise_cache is not None:
                        noise_cache[k] = gauss
                graph.add(
                    ff.crossview(
                        int(m.cv_frame[k]),
                        m.cv_pose[k],
                        m.cv_cov[k],
                        crossview_kernel,
                        k_u[k],
                        gaussian=gauss,
                    )
                )
            if k > 0 and np.isfinite(k_p[k - 1]).any() and keep[k - 1] and keep[k]:
                graph.add(
                    ff.crossview_pair(
                        int(m.cv_frame[k - 1]),
                        int(m.cv_frame[k]),
                        m.cv_pose[k - 1],
                        m.cv_pose[k],
                        m.cv_cov[k - 1],
                        m.cv_cov[k],
                        k_p[k - 1],
                        crossview_kernel,
                    )
                )
    if use_gps and m.gps_t.size:
        eps = ff.gps_epochs(m)
        if cfg.gps.bias.enabled:
            sig_u, sig_p = gps_chain_sigmas(
                m.gps_t, np.array([e.sigma_bias_m for e in eps]), cfg.gps.bias.tau_s
            )
            for k, ep in enumerate(eps):
                yaw_i = float(init[ep.frame, 2])
                p = compose(init[ep.frame], ep.delta)
                values.insert(G(k), gtsam.Pose2(float(p[0]), float(p[1]), 0.0))
                graph.add(ff.gps_link(ep, yaw_i))
                graph.add(ff.gps_unary(ep, sig_u[k]))
                graph.add(ff.gps_pin(ep))
                if k > 0 and np.isfinite(sig_p[k - 1]):
                    graph.add(ff.gps_pair(eps[k - 1], ep, sig_p[k - 1]))
        else:
            for ep in eps:
                total = float(np.hypot(ep.sigma_white_m, ep.sigma_bias_m))
                graph.add(ff.gps_white(ep.frame, ep.xy, total, ep.delta, float(init[ep.frame, 2])))
    return graph, values


def _add_crossview_bias(graph, values, ff, m, init, k_u, keep, kernel) -> None:
    """The rows with a slowly varying offset (``crossview.bias``): per row ``C(k)`` (its
    pose with the offset taken out; initial value its frame's), the link ``X(i) -> C(k)``
    (the row's error about the offset, with the AR(1) multipliers ``k_u`` of
    ``error_model: inflate``; left out for a row not in ``keep``), the offset's unary term
    and its pair term to the previous row (the offset's exact AR(1) chain, all rows)."""
    s_u, s_p = ff.crossview_bias_chain(m.t_s[m.cv_frame])
    for k in range(m.cv_frame.size):
        i = int(m.cv_frame[k])
        values.insert(C(k), gtsam.Pose2(*map(float, init[i])))
        if keep[k]:
            graph.add(ff.crossview_bias_link(i, k, m.cv_pose[k], m.cv_cov[k], kernel, k_u[k]))
        graph.add(ff.crossview_bias_unary(k, m.cv_pose[k], s_u[k]))
        if k > 0 and np.isfinite(s_p[k - 1]).any():
            graph.add(ff.crossview_bias_pair(k, m.cv_pose[k - 1], m.cv_pose[k], s_p[k - 1], kernel))


def crossview_mahalanobis2(m: Measurements, cfg: FusionConfig, values) -> np.ndarray:
    """Squared Mahalanobis distance (K,) of each cross-view row from the estimate in
    ``values``, with the row's claimed covariance (no kernel, no AR(1) weight); with a
    cross-view offset (``crossview.bias``), of the row's pose with its offset taken out
    (``C(k)``, the link's error)."""
    ff = FactorFactory(cfg)
    if cfg.crossview.bias.enabled:
        return np.array(
            [
                2.0 * ff.crossview_bias_link(int(i), k, pose, cov, "none").error(values)
                for k, (i, pose, cov) in enumerate(
                    zip(m.cv_frame, m.cv_pose, m.cv_cov, strict=True)
                )
            ]
        )
    return np.array(
        [
            2.0 * ff.crossview(int(i), pose, cov, "none").error(values)
            for i, pose, cov in zip(m.cv_frame, m.cv_pose, m.cv_cov, strict=True)
        ]
    )


def poses_from_values(values, n: int) -> np.ndarray:
    out = np.empty((n, 3))
    for i in range(n):
        p = values.atPose2(X(i))
        out[i] = (p.x(), p.y(), p.theta())
    return out
