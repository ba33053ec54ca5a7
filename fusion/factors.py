"""GTSAM factors and noise models of a drive, batch and online (:class:`FactorFactory`).

The model each factor belongs to (odometry between factors, cross-view priors and their
AR(1) chain, the GPS epochs with their bias chain, the Gauss-Markov odometry chain) is
described in :mod:`fusion.graph`; the chain weights come from :mod:`fusion.ar1`. Built-in
gtsam factors only (no Python CustomFactor, whose cost grows with the graph).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A, C, G, X

from sequences.frames import cov_world_to_body, rot2, wrap_angle

from . import ar1
from .config import FusionConfig, Kernel
from .inputs import Measurements

__all__ = [
    "A",
    "C",
    "FREE_SIGMA_MULT",
    "FREE_SIGMA_RAD",
    "FactorFactory",
    "G",
    "GpsEpoch",
    "PIN_SIGMA_RAD",
    "X",
    "robust",
]

#: Sigma (rad) of a factor row that must carry no information (the yaw of the GPS link).
FREE_SIGMA_RAD = 1.0e2
#: Sigma multiplier of a pair-factor axis that carries no link (an AR(1) chain axis whose
#: correlation is gone): the row's sigma times this is no information.
FREE_SIGMA_MULT = 1.0e4
#: Sigma (rad) pinning the yaw of the world-aligned GPS-epoch variables to 0.
PIN_SIGMA_RAD = 1.0e-3


def robust(noise, kernel: Kernel, threshold: float):
    """Wrap a Gaussian noise model in an m-estimator (threshold in whitened units)."""
    if kernel == "none":
        return noise
    if kernel == "huber":
        est = gtsam.noiseModel.mEstimator.Huber.Create(threshold)
    elif kernel == "cauchy":
        est = gtsam.noiseModel.mEstimator.Cauchy.Create(threshold)
    else:  # pragma: no cover - the config's Literal forbids it
        raise ValueError(f"unknown kernel {kernel}")
    return gtsam.noiseModel.Robust.Create(est, noise)


@dataclass
class GpsEpoch:
    """One GPS fix ready for the graph (world metres; delta in the frame's body frame)."""

    k: int
    frame: int
    t_s: float
    xy: np.ndarray
    sigma_white_m: float
    sigma_bias_m: float
    delta: np.ndarray


class FactorFactory:
    """Builds noise models and factors from a :class:`FusionConfig`; batch and online use it."""

    def __init__(self, cfg: FusionConfig):
        self.cfg = cfg

    # -- odometry
    def odometry(self, i: int, T_i_j: np.ndarray, cov_body: np.ndarray):
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov_body, dtype=float))
        return gtsam.BetweenFactorPose2(X(i), X(i + 1), gtsam.Pose2(*map(float, T_i_j)), noise)

    def vo_unary(self, i: int, j: int, V_local: np.ndarray, sigma: np.ndarray):
        """Unary term of the Gauss-Markov odometry error: ``A(j)^-1 X(i) = V_local``."""
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigma, dtype=float))
        return gtsam.BetweenFactorPose2(A(j), X(i), gtsam.Pose2(*map(float, V_local)), noise)

    def alignment_link(self, j: int, T_Oj_Ok: np.ndarray):
        """Consecutive alignment segments ``A(j) -> A(j+1)``: the odometry's motion between
        their origins, with the link's sigma (how much the alignment may change)."""
        gm = self.cfg.odometry.gauss_markov
        noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([gm.alignment_link_m, gm.alignment_link_m, gm.alignment_link_rad])
        )
        return gtsam.BetweenFactorPose2(A(j), A(j + 1), gtsam.Pose2(*map(float, T_Oj_Ok)), noise)

    # -- cross-view
    def crossview_inflation(self, frame_dt_s: float) -> np.ndarray:
        """Interior AR(1) variance factors ``(3,)`` (longitudinal, lateral, yaw: the vehicle
        frame) ``(1 + rho) / (1 - rho)``, ``rho = exp(-dt / tau)`` per axis, for rows
        ``frame_dt_s`` apart; 1 on an axis without correlation."""
        return ar1.interior_variance_factor(frame_dt_s, self.cfg.crossview.correlation_s_body())

    # A graph takes one of these per row, so they are written for one row (plain floats,
    # no broadcasting): building the factors was most of a batch solve's time.
    @staticmethod
    def _kernel_threshold(threshold: float, sigma_mult) -> float:
        """The whitened threshold for a factor whose sigmas are multiplied per axis by
        ``sigma_mult``: shrunk by the geometric mean of the position axes' multipliers, so
        an outlier is judged in about the same metres as without the multipliers."""
        if np.ndim(sigma_mult) == 0:
            return float(threshold) / float(sigma_mult)
        return float(threshold) / math.sqrt(float(sigma_mult[0]) * float(sigma_mult[1]))

    @staticmethod
    def _scaled(cov_b: np.ndarray, sigma_mult) -> np.ndarray:
        if np.ndim(sigma_mult) == 0:
            return cov_b * (float(sigma_mult) ** 2)
        m = np.asarray(sigma_mult, dtype=float)
        return cov_b * (m[:, None] * m[None, :])

    def crossview_gaussian(self, pose_w, cov_world, sigma_mult=1.0):
        """A row's Gaussian noise model: its covariance in its vehicle frame, scaled per
        axis by ``sigma_mult``. The same for every kernel, so a caller that builds a graph
        several times (the batch's stages) may keep it."""
        cov_b = self._scaled(cov_world_to_body(cov_world, float(pose_w[2])), sigma_mult)
        return gtsam.noiseModel.Gaussian.Covariance(cov_b)

    def _crossview_noise(self, pose_w, cov_world, kernel: Kernel | None, sigma_mult, gaussian=None):
        """A row's noise model: :meth:`crossview_gaussian` (or ``gaussian``, made by it for
        this row) with the preset's kernel (threshold shrunk to match)."""
        c = self.cfg.crossview
        if gaussian is None:
            gaussian = self.crossview_gaussian(pose_w, cov_world, sigma_mult)
        return robust(
            gaussian, kernel or c.kernel, self._kernel_threshold(c.kernel_threshold, sigma_mult)
        )

    def crossview(
        self,
        i: int,
        pose_w: np.ndarray,
        cov_world: np.ndarray,
        kernel: Kernel | None = None,
        sigma_mult=1.0,
        gaussian=None,
    ):
        """Unary cross-view factor; ``sigma_mult`` (scalar or ``(3,)`` per vehicle-frame
        axis) scales the claimed sigmas (AR(1) weights), and the kernel threshold shrinks
        with it (:meth:`_kernel_threshold`). ``gaussian``: the row's
        :meth:`crossview_gaussian` with the same ``sigma_mult``, if already made."""
        noise = self._crossview_noise(pose_w, cov_world, kernel, sigma_mult, gaussian)
        return gtsam.PriorFactorPose2(X(i), gtsam.Pose2(*map(float, pose_w)), noise)

    def crossview_position(self, i: int, pose_w: np.ndarray, cov_world: np.ndarray, sigma_mult=1.0):
        """A cross-view row's position only (``PoseTranslationPrior2D``: the world-frame
        position difference, the row's marginal position covariance and the preset's
        kernel), for rows whose heading is not yet to be trusted (the tracker's start-up)."""
        c = self.cfg.crossview
        yaw = float(pose_w[2])
        cov_b = self._scaled(cov_world_to_body(cov_world, yaw), sigma_mult)
        R = rot2(yaw)
        noise = robust(
            gtsam.noiseModel.Gaussian.Covariance(R @ cov_b[:2, :2] @ R.T),
            c.kernel,
            self._kernel_threshold(c.kernel_threshold, sigma_mult),
        )
        return gtsam.PoseTranslationPrior2D(X(i), gtsam.Point2(*map(float, pose_w[:2])), noise)

    def crossview_bias_link(
        self,
        i: int,
        k: int,
        pose_w: np.ndarray,
        cov_world: np.ndarray,
        kernel: Kernel | None = None,
        sigma_mult=1.0,
    ):
        """With a cross-view offset (``crossview.bias``): row ``k``'s error about its offset,
        ``X(i) -> C(k)`` measured as the identity, ``C(k)`` the row's pose with its offset
        taken out. The covariance, its AR(1) multipliers and the kernel are those of
        :meth:`crossview` (the error is in the frame of ``X(i)``, the row's vehicle frame
        to first order)."""
        noise = self._crossview_noise(pose_w, cov_world, kernel, sigma_mult)
        return gtsam.BetweenFactorPose2(X(i), C(k), gtsam.Pose2(), noise)

    def crossview_total_cov(self, pose_w: np.ndarray, cov_world: np.ndarray) -> np.ndarray:
        """A row's spread about the truth (world frame): its fitted claim plus, with
        ``crossview.bias``, the offset's stationary covariance in the row's vehicle frame.
        What one row is tested and trusted with where the offset is not a variable (the
        tracker's gate and start-up rows)."""
        b = self.cfg.crossview.bias
        cov = np.asarray(cov_world, dtype=float)
        if not b.enabled:
            return cov
        R = np.eye(3)
        R[:2, :2] = rot2(float(pose_w[2]))
        return cov + R @ np.diag(b.sigma_body() ** 2) @ R.T

    @staticmethod
    def crossview_bias_unary(k: int, pose_w: np.ndarray, sigma_body: np.ndarray):
        """The offset's unary term ``|b_k|^2``: ``C(k)`` at the row's pose ``z_k``, the error
        in the row's vehicle frame, sigmas ``(3,)`` (m, m, rad) from the AR(1) chain."""
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigma_body, dtype=float))
        return gtsam.PriorFactorPose2(C(k), gtsam.Pose2(*map(float, pose_w)), noise)

    def crossview_bias_pair(
        self,
        k: int,
        pose_a: np.ndarray,
        pose_b: np.ndarray,
        sigma_body: np.ndarray,
        kernel: Kernel | None = None,
    ):
        """The offset's change between consecutive rows ``k-1, k``: ``C(k-1) -> C(k)``
        measured as ``z_{k-1}^-1 z_k`` (sigmas ``(3,)``, inf on an axis without a link).
        Robust, so that a failure row is not read as a jump of the offset."""
        s = np.asarray(sigma_body, dtype=float).copy()
        free = ~np.isfinite(s)
        s[free] = FREE_SIGMA_MULT
        meas = gtsam.Pose2(*map(float, pose_a)).between(gtsam.Pose2(*map(float, pose_b)))
        noise = robust(
            gtsam.noiseModel.Diagonal.Sigmas(s),
            kernel or self.cfg.crossview.kernel,
            self.cfg.crossview.kernel_threshold,
        )
        return gtsam.BetweenFactorPose2(C(k - 1), C(k), meas, noise)

    def crossview_bias_chain(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sigmas of the offset's AR(1) chain over rows at ``t_s``: unary ``(K, 3)``, pair
        ``(K-1, 3)`` (inf: no link on that axis), per vehicle-frame axis (m, m, rad)."""
        b = self.cfg.crossview.bias
        t = np.asarray(t_s, dtype=float)
        sig, tau = b.sigma_body(), b.tau_s_body()
        s_u, s_p = np.empty((t.size, 3)), np.empty((max(t.size - 1, 0), 3))
        for a in range(3):
            s_u[:, a], s_p[:, a] = ar1.chain_sigmas(t, np.full(t.size, sig[a]), float(tau[a]))
        return s_u, s_p

    def crossview_pair(
        self,
        i: int,
        j: int,
        pose_i: np.ndarray,
        pose_j: np.ndarray,
        cov_i: np.ndarray,
        cov_j: np.ndarray,
        sigma_mult,
        kernel: Kernel | None = None,
    ):
        """Pair term of the AR(1) chain of cross-view errors: the change of error between
        consecutive rows, ``Between(X(i), X(j))`` measured as ``z_i^-1 z_j``; ``sigma_mult``
        per axis (an axis without a link has an infinite one: it carries nothing)."""
        c = self.cfg.crossview
        cov_b = 0.5 * (
            cov_world_to_body(cov_i, float(pose_i[2])) + cov_world_to_body(cov_j, float(pose_j[2]))
        )
        m = np.broadcast_to(np.asarray(sigma_mult, dtype=float), (3,)).copy()
        m[~np.isfinite(m)] = FREE_SIGMA_MULT
        noise = robust(
            gtsam.noiseModel.Gaussian.Covariance(self._scaled(cov_b, m)),
            kernel or c.kernel,
            self._kernel_threshold(c.kernel_threshold, m),
        )
        meas = gtsam.Pose2(*map(float, pose_i)).between(gtsam.Pose2(*map(float, pose_j)))
        return gtsam.BetweenFactorPose2(X(i), X(j), meas, noise)

    def crossview_chain(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sigma multipliers per vehicle-frame axis (unary ``(K, 3)``, pair ``(K-1, 3)``, inf
        = no pair on that axis) for rows at times ``t_s``: ``inflate`` the interior factor
        of each axis at the rows' median spacing, ``ar1_chain`` each axis's exact AR(1)
        chain (:func:`fusion.ar1.chain_sigmas`)."""
        c = self.cfg.crossview
        t = np.asarray(t_s, dtype=float)
        tau = c.correlation_s_body()
        no_pairs = np.full((max(t.size - 1, 0), 3), np.inf)
        if c.error_model == "inflate":
            gaps = np.diff(t)
            infl = self.crossview_inflation(float(np.median(gaps))) if gaps.size else np.ones(3)
            return np.tile(np.sqrt(infl), (t.size, 1)), no_pairs
        k_u, k_p = np.ones((t.size, 3)), no_pairs
        for a in range(3):
            if tau[a] > 0.0:
                k_u[:, a], k_p[:, a] = ar1.chain_sigmas(t, np.ones(t.size), float(tau[a]))
        return k_u, k_p

    # -- GPS
    def split_sigma(self, sigma_total_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-axis (white, bias) sigmas from a fix's reported total sigma."""
        b = self.cfg.gps.bias
        s = np.asarray(sigma_total_m, dtype=float)
        if b.sigma_m is not None:
            s_b = np.full(s.shape, b.sigma_m)
            s_w = np.sqrt(np.maximum(s**2 - b.sigma_m**2, (0.2 * s) ** 2))
        else:
            s_b = np.sqrt(b.variance_fraction) * s
            s_w = np.sqrt(1.0 - b.variance_fraction) * s
        return s_w, s_b

    def _gps_noise(self, sigma: float, pinned: bool):
        g = self.cfg.gps
        if pinned:
            base = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma, sigma, PIN_SIGMA_RAD]))
        else:
            base = gtsam.noiseModel.Isotropic.Sigma(2, sigma)
        return robust(base, g.kernel, g.kernel_threshold)

    def gps_white(
        self, frame: int, xy: np.ndarray, sigma_m: float, delta: np.ndarray, yaw_i: float
    ):
        """White-noise GPS: translation prior on the frame, shifted by the motion to the fix."""
        z = np.asarray(xy, dtype=float) - rot2(yaw_i) @ np.asarray(delta[:2], dtype=float)
        return gtsam.PoseTranslationPrior2D(
            X(frame), gtsam.Point2(*z), self._gps_noise(float(sigma_m), pinned=False)
        )

    def gps_link(self, ep: GpsEpoch, yaw_i: float):
        """X(i) -> G(k): the white part, measured in the vehicle frame (isotropic)."""
        noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([ep.sigma_white_m, ep.sigma_white_m, FREE_SIGMA_RAD])
        )
        meas = gtsam.Pose2(float(ep.delta[0]), float(ep.delta[1]), float(wrap_angle(-yaw_i)))
        return gtsam.BetweenFactorPose2(X(ep.frame), G(ep.k), meas, noise)

    def gps_unary(self, ep: GpsEpoch, sigma_u: float):
        return gtsam.PoseTranslationPrior2D(
            G(ep.k), gtsam.Point2(*map(float, ep.xy)), self._gps_noise(float(sigma_u), False)
        )

    def gps_pin(self, ep: GpsEpoch):
        return gtsam.PoseRotationPrior2D(
            G(ep.k), gtsam.Rot2(0.0), gtsam.noiseModel.Isotropic.Sigma(1, PIN_SIGMA_RAD)
        )

    def gps_pair(self, a: GpsEpoch, b: GpsEpoch, sigma_p: float):
        d = np.asarray(b.xy, dtype=float) - np.asarray(a.xy, dtype=float)
        return gtsam.BetweenFactorPose2(
            G(a.k),
            G(b.k),
            gtsam.Pose2(float(d[0]), float(d[1]), 0.0),
            self._gps_noise(float(sigma_p), pinned=True),
        )

    def gps_epochs(self, m: Measurements) -> list[GpsEpoch]:
        s_w, s_b = self.split_sigma(m.gps_sigma_m)
        return [
            GpsEpoch(
                k,
                int(m.gps_frame[k]),
                float(m.gps_t[k]),
                m.gps_xy[k],
                float(s_w[k]),
                float(s_b[k]),
                m.gps_delta[k],
            )
            for k in range(m.gps_t.size)
        ]
