"""Gauss-Markov odometry error model (``odometry.error_model: gauss_markov``): the chain's
unary weights, the batch on a drive whose odometry error is drawn from that process, and
the online tracker against the batch."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fusion.config import FusionConfig
from fusion.graph import ar1_unary_weights, vo_chain
from fusion.metrics import coverage_95, per_frame_errors
from fusion.replay import replay
from fusion.smoother import smooth
from fusion.synthetic import synthetic_measurements
from sequences.frames import between, wrap_angle

SIGMA_M, SIGMA_YAW_RAD, CORR_M, CORR_YAW_M = 0.3, 0.01, 100.0, 20.0


def _cfg(model: str = "gauss_markov", **gm) -> FusionConfig:
    d = FusionConfig().model_dump()
    d["odometry"]["error_model"] = model
    d["odometry"]["gauss_markov"].update(
        {
            "sigma_m": SIGMA_M,
            "sigma_yaw_rad": SIGMA_YAW_RAD,
            "correlation_m": CORR_M,
            "correlation_yaw_m": CORR_YAW_M,
            **gm,
        }
    )
    d["isam2"]["crossview_gate"]["enabled"] = False
    return FusionConfig.model_validate(d, strict=False)


def _gm_odometry(m, seed: int):
    """``m`` with its odometry replaced by the motions of the true trajectory plus a
    stationary Gauss-Markov error over distance (world-frame position, yaw), and the
    covariance of the increments that process implies (the pair terms)."""
    rng = np.random.default_rng(seed)
    truth = m.truth
    d = np.hypot(*np.diff(truth[:, :2], axis=0).T)
    phi_p, phi_y = np.exp(-d / CORR_M), np.exp(-d / CORR_YAW_M)
    e = np.zeros((truth.shape[0], 3))
    e[0] = rng.normal(0.0, [SIGMA_M, SIGMA_M, SIGMA_YAW_RAD])
    for i in range(1, truth.shape[0]):
        phi = np.array([phi_p[i - 1], phi_p[i - 1], phi_y[i - 1]])
        s = np.array([SIGMA_M, SIGMA_M, SIGMA_YAW_RAD]) * np.sqrt(1.0 - phi**2)
        e[i] = phi * e[i - 1] + rng.normal(0.0, s)
    V = truth + e
    V[:, 2] = wrap_angle(V[:, 2])
    odo_T = between(V[:-1], V[1:])
    var_p = SIGMA_M**2 * (1 - phi_p**2) / phi_p  # the exact chain's pair variances
    var_y = SIGMA_YAW_RAD**2 * (1 - phi_y**2) / phi_y
    cov = np.zeros((d.size, 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = var_p
    cov[:, 2, 2] = var_y
    return replace(m, odo_T=odo_T, odo_cov=cov)


def test_chain_unary_weights_rebuild_the_stationary_prior():
    """With all steps equal the weights sum to the stationary prior's total information:
    ends 1/(1+phi), interior (1-phi)/(1+phi)."""
    phi = np.full(9, 0.9)
    w = ar1_unary_weights(phi)
    np.testing.assert_allclose(w[[0, -1]], 1 / 1.9)
    np.testing.assert_allclose(w[1:-1], 0.1 / 1.9)
    assert ar1_unary_weights(np.zeros(0)).tolist() == [1.0]


def test_chain_segments_and_bridges():
    """Segments every 50 m of odometry, linked; a bridged interval starts an unlinked one."""
    cfg = _cfg(alignment_segment_m=50.0)
    odo_T = np.tile([1.0, 0.0, 0.01], (200, 1))
    bridged = np.zeros(200, bool)
    bridged[120] = True
    c = vo_chain(odo_T, bridged, cfg.odometry.gauss_markov)
    assert c.first.tolist() == [0, 50, 100, 121, 171]
    assert [j for j, _ in c.links] == [0, 1, 3]
    np.testing.assert_allclose(c.V_local[c.first], 0.0, atol=1e-12)  # each segment's origin
    # A bridge breaks the chain: the frames on either side are chain ends (large weight).
    assert c.sigma[121, 0] < 3 * SIGMA_M and c.sigma[120, 0] < 3 * SIGMA_M
    assert c.sigma[60, 0] > 10 * SIGMA_M


@pytest.mark.slow
def test_gauss_markov_model_is_consistent_and_beats_random_walk_on_gm_odometry():
    """Odometry whose error is a Gauss-Markov process (bounded, correlated over 100 m): the
    random-walk model, with the very same (correct) between factors, lets the error grow
    without bound and so claims too much uncertainty and averages worse; the Gauss-Markov
    model knows the error stays within sigma of the aligned odometry."""
    meds, covs = {}, {}
    for model in ("random_walk", "gauss_markov"):
        cfg = _cfg(model)
        for seed in (0, 1):
            m = _gm_odometry(synthetic_measurements(1500, seed=seed, cfg=cfg), seed)
            r = smooth(m, cfg)
            meds.setdefault(model, []).append(
                float(np.median(per_frame_errors(r.poses, m.truth)["position"]))
            )
            covs.setdefault(model, []).append(coverage_95(r.poses, r.cov_xy_world(), m.truth))
    gm, rw = np.array(meds["gauss_markov"]), np.array(meds["random_walk"])
    assert (gm < 0.9 * rw).all(), (gm, rw)
    assert 0.85 <= np.mean(covs["gauss_markov"]) <= 0.99, covs
    assert np.mean(covs["random_walk"]) > np.mean(covs["gauss_markov"]), covs


@pytest.mark.slow
def test_online_chain_matches_the_batch():
    """The tracker's chain (newest frame at its chain-end weight, replaced when the next
    frame comes) gives the batch answer at the end, and each filtering answer is the
    batch answer of the data so far; with alignment segments too. The unaries are tight
    enough here (0.3 m) to move the answer away from the random-walk model's."""

    def cfg_of(model: str, **gm) -> FusionConfig:
        d = _cfg(model, sigma_m=0.3, **gm).model_dump()
        d["isam2"]["relinearize_threshold"] = 1e-4
        d["odometry"]["scale_calibration"]["enabled"] = False
        return FusionConfig.model_validate(d, strict=False)

    m = synthetic_measurements(320, seed=12, cfg=FusionConfig(), crossview_preset=None)
    rw = smooth(m, cfg_of("random_walk"), marginals=False).poses
    for gm in ({}, {"alignment_segment_m": 60.0}):
        cfg = cfg_of("gauss_markov", **gm)
        tr = replay(m, cfg, covariance=False)
        batch = smooth(m, cfg, marginals=False).poses
        assert np.hypot(*(batch[:, :2] - rw[:, :2]).T).max() > 0.05, gm  # the model acts
        assert np.hypot(*(tr.final_poses[:, :2] - batch[:, :2]).T).max() < 0.005, gm
        for i in (30, 60, 155):
            b = smooth(m.up_to(float(m.t_s[i])), cfg, marginals=False).poses[-1]
            assert np.hypot(*(tr.filter_poses[i, :2] - b[:2])) < 0.02, (gm, i)


@pytest.mark.slow
def test_fixed_lag_keeps_the_alignment_alive():
    """Under a fixed lag the alignment variable is as old as the drive: its timestamp is
    renewed every frame, so it is never marginalized while frames still use it."""
    for gm in ({}, {"alignment_segment_m": 40.0}):
        cfg = _cfg(**gm)
        m = synthetic_measurements(150, seed=3, cfg=cfg)
        tr = replay(m, cfg, fixed_lag_s=3.0, covariance=False)
        assert np.isfinite(tr.filter_poses).all(), gm
        assert np.median(per_frame_errors(tr.filter_poses, m.truth)["position"]) < 1.0, gm
