"""The drive's own cross-view noise level, read from the batch's residuals.

A preset's cross-view variances are fitted on a few drives; on another drive the network
may err more (a town it never saw) or less. The rows' residuals about the batch answer
tell which, without ground truth: for a unary row with covariance ``R`` on a pose whose
marginal is ``P``, the residual's variance is ``R - P`` (the answer leans towards the row),
so ``r^2 / (R - P)`` has expectation 1 on each axis where the model is right. The median
over the accepted rows, divided by chi-square's (1 dof) median, is robust to the
shoulder of rows a metre or two off that the kernel keeps. It reads below 1 even on the
drives the model is fitted on (0.5-0.8: the variances are fitted to the errors' mean
square, which their heavy tail lifts above the median, and the answer follows correlated
rows more closely than ``R - P`` allows), so it is compared with its own value on those
drives, ``crossview.adapt.reference`` (``satfuse fit-noise``): a ratio of 1 is a drive like
them. Where the ratio is above 1 the batch's marginals are taken with the rows' variances
times it (:func:`widened`), so a drive whose rows err more than the fit drives' gets
wider ellipses; the answer is not re-solved.
"""

from __future__ import annotations

import numpy as np

from sequences.frames import between, cov_world_to_body

from .config import FusionConfig
from .inputs import Measurements, _replace, inflate_vehicle_axes
from .metrics import CHI2_1DOF_MEDIAN

#: ``R - P`` is taken as at least this share of ``R``: a row that pins its own pose (the
#: pose's marginal near the row's covariance) leaves a residual that says little of the
#: noise, and its ratio would be mostly the noise of the difference.
MIN_REDUNDANCY = 0.05

__all__ = [
    "MIN_REDUNDANCY",
    "adapted_rows",
    "drive_ratio",
    "residual_variance_factors",
    "widened",
]


def residual_variance_factors(
    m: Measurements, poses: np.ndarray, cov_body: np.ndarray, rows: np.ndarray
) -> np.ndarray:
    """``(3,)`` per axis (longitudinal, lateral, yaw of each row's vehicle frame): the
    median of ``r^2 / max(R - P, MIN_REDUNDANCY R)`` over the cross-view ``rows`` (a
    boolean mask) divided by chi-square's (1 dof) median; ``poses`` (N, 3) the answer,
    ``cov_body`` (N, 3, 3) its marginals in each pose's body frame. NaN without rows."""
    rows = np.asarray(rows, dtype=bool)
    if not rows.any():
        return np.full(3, np.nan)
    z = np.asarray(m.cv_pose, dtype=float)[rows]
    f = np.asarray(m.cv_frame)[rows]
    r = between(z, np.asarray(poses, dtype=float)[f])  # the answer in the row's frame
    R = np.diagonal(cov_world_to_body(np.asarray(m.cv_cov)[rows], z[:, 2]), axis1=1, axis2=2)
    # The pose's body frame and the row's differ by the row's yaw error (about a degree):
    # the marginal is read in the pose's own frame.
    P = np.diagonal(np.asarray(cov_body)[f], axis1=1, axis2=2)
    ratio = r**2 / np.maximum(R - P, MIN_REDUNDANCY * R)
    return np.median(ratio, axis=0) / CHI2_1DOF_MEDIAN


def drive_ratio(factors: np.ndarray, cfg: FusionConfig) -> np.ndarray:
    """``(3,)``: the drive's residual variance factors over the preset's reference."""
    return np.asarray(factors, dtype=float) / cfg.crossview.adapt.reference_body()


def widened(ratio: np.ndarray) -> np.ndarray:
    """The factors the covariance is taken at: the ratio where it is above 1, else 1. A
    drive whose residuals say its rows err more than the fitted model claims widens the
    ellipses; one whose residuals look better than the fit drives' keeps the fitted model:
    the drive's median is noisy (a few hundred correlated rows), and narrowing on it cost
    the fit drives' own coverage (docs/fusion.md, "The drive's own noise level")."""
    r = np.asarray(ratio, dtype=float)
    return np.where(np.isfinite(r), np.maximum(r, 1.0), 1.0)


def adapted_rows(m: Measurements, ratio: np.ndarray) -> Measurements:
    """``m`` with every cross-view row's covariance times ``ratio`` (3,) per axis of the
    row's vehicle frame."""
    cov = inflate_vehicle_axes(np.asarray(m.cv_cov), np.asarray(m.cv_pose)[:, 2], ratio)
    return _replace(m, cv_cov=cov)
