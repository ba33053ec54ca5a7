"""Per-frame measurement covariance of the network's pose, calibrated on a validation split.

Shape: the weighted least-squares (Gauss-Newton) covariance of (t_forward, t_left, yaw) from
the Procrustes solve, ``sigma^2 (J^T W J)^-1`` with the weights normalised to sum 1 and
``sigma^2`` the weighted mean squared residual, divided by the effective number of weighted
points ``n_eff = (sum w)^2 / sum w^2`` (confident, consistent frames get small ellipses).
Neighbouring BEV cells are far from independent, so this shape is too small by an unknown
factor: one scale ``s`` is fitted on a validation split so that 95% of its frames fall inside
their 95% position ellipse (``s = q95(d^2) / chi2_2(0.95)``, d^2 the position Mahalanobis
distance under the raw covariance). Covariances are in the prior's body frame (forward,
left, yaw); :func:`to_world` rotates them into ENU (east, north, yaw).

The raw size says less than its full value: frames that lock onto the wrong street can be as
self-consistent as the right ones. :class:`Calibration` therefore has a second parameter, a
power ``a`` on each frame's size ``t = tr(S_pos) / 2``: ``cov = s * S * t^(a - 1)`` (``a = 1``:
the plain scale; ``a = 0``: one size for all frames, the shape's orientation kept).
:func:`fit_calibration` picks, on the validation split, the ``a`` whose 95%-fitted scale gives
the smallest median position sigma: the tightest ellipses that still hold 95% of its frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CHI2_2DOF_95 = 5.991464547107979  # chi-square quantile, 2 degrees of freedom, p = 0.95
CHI2_3DOF_95 = 7.814727903251178
MIN_VAR_FLOOR = 1e-8  # keeps a perfect-fit frame invertible (m^2 / rad^2)


def shaped_covariance(cov_raw: np.ndarray, n_eff: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` uncalibrated covariance of each frame (prior frame)."""
    cov = np.asarray(cov_raw, float) / np.maximum(np.asarray(n_eff, float), 1.0)[:, None, None]
    return cov + MIN_VAR_FLOOR * np.eye(3)[None]


def _offset_errors(T_pred: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    e = np.asarray(T_pred, float) - np.asarray(T_true, float)
    e[:, 2] = np.arctan2(np.sin(e[:, 2]), np.cos(e[:, 2]))
    return e


def mahalanobis2_position(cov: np.ndarray, err: np.ndarray) -> np.ndarray:
    S = cov[:, :2, :2]
    e = err[:, :2]
    return np.einsum("ni,nij,nj->n", e, np.linalg.inv(S), e)


def fit_scale(
    cov_shape: np.ndarray, T_pred: np.ndarray, T_true: np.ndarray, p: float = 0.95
) -> float:
    """The one calibration factor: ``quantile_p(d^2) / chi2_2(p)`` (p = 0.95 only)."""
    if abs(p - 0.95) > 1e-12:
        raise ValueError("only the 95% ellipse is tabulated")
    d2 = mahalanobis2_position(cov_shape, _offset_errors(T_pred, T_true))
    if d2.size == 0:
        raise ValueError("no frames to calibrate on")
    return float(np.quantile(d2, p) / CHI2_2DOF_95)


@dataclass(frozen=True)
class Calibration:
    """``cov = scale * S * t^(power - 1)``, ``t = tr(S_pos) / 2`` of the uncalibrated ``S``."""

    scale: float
    power: float = 1.0

    def apply(self, cov_shape: np.ndarray) -> np.ndarray:
        cov = np.asarray(cov_shape, float)
        if self.power == 1.0:
            return cov * self.scale
        t = np.trace(cov[..., :2, :2], axis1=-2, axis2=-1) / 2.0
        return cov * (self.scale * t ** (self.power - 1.0))[..., None, None]

    def as_dict(self) -> dict[str, float]:
        return {"cov_scale": float(self.scale), "cov_power": float(self.power)}

    @classmethod
    def from_dict(cls, d: dict | None) -> Calibration | None:
        """From a checkpoint's or eval JSON's ``calibration`` (None when it has none)."""
        if not d or "cov_scale" not in d:
            return None
        return cls(float(d["cov_scale"]), float(d.get("cov_power", 1.0)))


def fit_calibration(
    cov_shape: np.ndarray,
    T_pred: np.ndarray,
    T_true: np.ndarray,
    powers: np.ndarray | None = None,
) -> Calibration:
    """Scale and power fitted on a validation split (see the module docstring)."""
    powers = np.linspace(0.0, 1.5, 31) if powers is None else np.asarray(powers, float)
    best, best_sigma = None, np.inf
    for a in powers:
        shaped = Calibration(1.0, float(a)).apply(cov_shape)
        c = Calibration(fit_scale(shaped, T_pred, T_true), float(a))
        sigma = np.median(np.sqrt(np.trace(c.apply(cov_shape)[:, :2, :2], axis1=1, axis2=2) / 2))
        if sigma < best_sigma:  # ties (none in practice) keep the smaller power
            best, best_sigma = c, sigma
    return best


def coverage(cov: np.ndarray, T_pred: np.ndarray, T_true: np.ndarray) -> dict[str, float]:
    """Share of frames inside their 95% position ellipse (and 3-DoF 95% ellipsoid)."""
    err = _offset_errors(T_pred, T_true)
    d2 = mahalanobis2_position(cov, err)
    d3 = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err)
    return {
        "position_95_coverage_pct": float(100 * np.mean(d2 <= CHI2_2DOF_95)),
        "pose_95_coverage_pct": float(100 * np.mean(d3 <= CHI2_3DOF_95)),
        "median_sigma_pos_m": float(
            np.median(np.sqrt(np.trace(cov[:, :2, :2], axis1=1, axis2=2) / 2))
        ),
    }


def to_world(cov_prior: np.ndarray, yaw_prior_rad: np.ndarray) -> np.ndarray:
    """Rotate prior-frame (forward, left, yaw) covariances into world (east, north, yaw): R S R^T."""
    yaw = np.asarray(yaw_prior_rad, float)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    R[..., 2, 2] = 1.0
    return R @ np.asarray(cov_prior, float) @ np.swapaxes(R, -1, -2)
