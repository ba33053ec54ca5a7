"""The cross-view offset state (``crossview.bias``): rows that err alike for tens of
seconds, batch and online."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pydantic import ValidationError

from fusion.config import FusionConfig
from fusion.metrics import coverage_95
from fusion.replay import replay
from fusion.smoother import smooth
from fusion.synthetic import synthetic_measurements
from sequences.frames import rot2, wrap_angle

#: The rows' own error (claimed exactly) and their offset, per vehicle-frame axis.
WHITE = np.array([0.4, 0.25, 0.004])
OFFSET = np.array([1.2, 0.8, 0.01])
OFFSET_TAU_S = 20.0


def _cfg(bias: bool, sigma=OFFSET, tau_s=OFFSET_TAU_S, gate: bool = False, kernel=None, **isam2):
    d = FusionConfig().model_dump()
    if kernel is not None:
        d["crossview"]["kernel"] = kernel
    d["crossview"]["error_correlation_s"] = 0.0  # the rows' own errors are white here
    d["crossview"]["bias"] = {
        "enabled": bias,
        "sigma_long_m": float(sigma[0]),
        "sigma_lat_m": float(sigma[1]),
        "sigma_yaw_rad": float(sigma[2]),
        "tau_s": tau_s,
    }
    d["isam2"]["crossview_gate"]["enabled"] = gate
    d["isam2"].update(isam2)
    return FusionConfig.model_validate(d, strict=False)


def _offset_drive(n: int, seed: int, every: int = 1):
    """A synthetic drive whose cross-view rows carry a Gauss-Markov offset in the vehicle
    frame (``OFFSET``, ``OFFSET_TAU_S``) on top of white errors they claim exactly."""
    m = synthetic_measurements(n, seed=seed, crossview_preset=None)
    rng = np.random.default_rng([seed, 99])
    frames = np.arange(0, n, every)
    t = m.t_s[frames]
    phi = np.exp(-np.diff(t, prepend=t[0]) / OFFSET_TAU_S)
    b = np.empty((frames.size, 3))
    b[0] = OFFSET * rng.normal(size=3)
    for k in range(1, frames.size):
        b[k] = phi[k] * b[k - 1] + OFFSET * np.sqrt(1 - phi[k] ** 2) * rng.normal(size=3)
    e = b + WHITE * rng.normal(size=(frames.size, 3))
    truth = m.truth[frames]
    xy = truth[:, :2] + np.einsum("kij,kj->ki", rot2(truth[:, 2]), e[:, :2])
    pose = np.column_stack([xy, wrap_angle(truth[:, 2] + e[:, 2])])
    R = np.zeros((frames.size, 3, 3))
    R[:, :2, :2] = rot2(truth[:, 2])
    R[:, 2, 2] = 1.0
    cov = R @ np.diag(WHITE**2) @ np.swapaxes(R, 1, 2)
    return replace(m, cv_frame=frames, cv_pose=pose, cv_cov=cov, cv_score=np.full(frames.size, 0.9))


@pytest.mark.slow
def test_offset_state_makes_the_batch_honest():
    """Rows 1.2 / 0.8 m off for 20 s at a time, each claiming 0.4 / 0.25 m: without the
    offset the batch believes their average to centimetres; with it, the 95 % ellipse
    holds the truth about 95 % of the time, and the estimate is no worse."""
    shares, errors = {False: [], True: []}, {False: [], True: []}
    for seed in (0, 1, 2):
        m = _offset_drive(600, seed)
        for bias in (False, True):
            r = smooth(m, _cfg(bias))
            shares[bias].append(coverage_95(r.poses, r.cov_xy_world(), m.truth))
            errors[bias].append(np.hypot(*(r.poses[:, :2] - m.truth[:, :2]).T))
    assert np.mean(shares[False]) < 0.5
    assert 0.85 <= np.mean(shares[True]) <= 1.0
    assert np.median(np.concatenate(errors[True])) <= 1.05 * np.median(
        np.concatenate(errors[False])
    )


def test_negligible_offset_is_the_plain_graph():
    """An offset of a millimetre (and a microradian) changes nothing: the rows' link is
    the plain cross-view factor."""
    m = _offset_drive(300, 3)
    plain = smooth(m, _cfg(False), marginals=False).poses
    tiny = smooth(m, _cfg(True, sigma=np.array([1e-3, 1e-3, 1e-6])), marginals=False).poses
    assert np.abs(plain[:, :2] - tiny[:, :2]).max() < 0.01


def test_tracker_with_offset_is_the_batch_of_the_data_so_far():
    """Online, the newest row's offset carries the chain-end weight at once and is
    lowered when the next row comes: each filtering answer is the batch answer of the rows
    so far, and the end-of-drive answer is the batch one. Rows every other frame; no
    kernel, so that the batch's Huber-then-Cauchy stages are not what differs (with Cauchy
    the answers differ by up to 6 cm on this drive, with Huber by 1.5 cm)."""
    cfg = _cfg(True, kernel="none", relinearize_threshold=1e-4)
    m = _offset_drive(300, 4, every=2)
    tr = replay(m, cfg, covariance=False)
    for i in (40, 151, 299):
        batch = smooth(m.up_to(float(m.t_s[i])), cfg, marginals=False).poses[-1]
        assert np.hypot(*(tr.filter_poses[i, :2] - batch[:2])) < 0.005, i
    full = smooth(m, cfg, marginals=False).poses
    assert np.abs(tr.final_poses[:, :2] - full[:, :2]).max() < 0.005


@pytest.mark.slow
def test_tracker_with_offset_under_a_fixed_lag():
    """The offset variables leave the window with their frames: a fixed-lag run covers
    every frame with a finite covariance and is as accurate as the full iSAM2 run (their
    answers differ by about 7 cm, the marginalized Cauchy rows' linearization)."""
    cfg = _cfg(True, gate=True)
    m = _offset_drive(250, 5)
    full = replay(m, cfg, covariance=False)
    lag = replay(m, cfg, fixed_lag_s=8.0, output_lags_s=(2.0,))
    assert lag.filter_cov is not None and np.isfinite(lag.filter_cov).all()
    err_lag = np.median(np.hypot(*(lag.filter_poses[:, :2] - m.truth[:, :2]).T))
    err_full = np.median(np.hypot(*(full.filter_poses[:, :2] - m.truth[:, :2]).T))
    assert err_lag <= 1.1 * err_full


def test_offset_needs_the_inflate_model():
    d = FusionConfig().model_dump()
    d["crossview"]["error_model"] = "ar1_chain"
    d["crossview"]["bias"]["enabled"] = True
    with pytest.raises(ValidationError, match="crossview.bias needs error_model: inflate"):
        FusionConfig.model_validate(d, strict=False)
