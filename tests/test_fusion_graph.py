"""Factor graph and batch smoother on synthetic drives with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.config import FusionConfig
from fusion.graph import gps_chain_sigmas
from fusion.metrics import coverage_95, per_frame_errors
from fusion.smoother import smooth
from fusion.synthetic import synthetic_measurements
from sequences.errors import SatfuseError


def _cfg(**parts) -> FusionConfig:
    d = FusionConfig().model_dump()
    for k, v in parts.items():
        for kk, vv in v.items():
            if isinstance(vv, dict):
                d[k][kk].update(vv)
            else:
                d[k][kk] = vv
    return FusionConfig.model_validate(d, strict=False)


def _median(poses, truth) -> float:
    return float(np.median(per_frame_errors(poses, truth)["position"]))


def test_ar1_chain_decomposition_is_exact():
    """Unary + pair terms rebuild the AR(1) precision matrix, irregular spacing included."""
    t = np.array([0.0, 1.0, 2.5, 3.0, 7.0, 8.0])
    sigma, tau = 2.0, 3.0
    sig_u, sig_p = gps_chain_sigmas(t, np.full(t.size, sigma), tau)
    K = t.size
    Q = np.diag(1.0 / sig_u**2)
    for k in range(K - 1):
        w = 1.0 / sig_p[k] ** 2
        Q[k, k] += w
        Q[k + 1, k + 1] += w
        Q[k, k + 1] -= w
        Q[k + 1, k] -= w
    # Exact covariance of a stationary Gauss-Markov process: sigma^2 exp(-|dt| / tau).
    C = sigma**2 * np.exp(-np.abs(t[:, None] - t[None, :]) / tau)
    np.testing.assert_allclose(np.linalg.inv(Q), C, rtol=1e-9, atol=1e-9)


def test_graph_recovers_a_synthetic_trajectory():
    cfg = FusionConfig()
    m = synthetic_measurements(800, seed=1, cfg=cfg, crossview_preset="kitti_same_area")
    r = smooth(m, cfg)
    e = per_frame_errors(r.poses, m.truth)
    cv = per_frame_errors(m.cv_pose, m.truth[m.cv_frame])
    assert np.median(e["position"]) < 0.25
    assert np.median(e["position"]) < 0.6 * np.median(cv["position"])
    assert np.median(e["yaw_deg"]) < 0.5
    assert r.cov_body is not None and r.cov_body.shape == (800, 3, 3)
    assert 0.8 <= coverage_95(r.poses, r.cov_xy_world(), m.truth) <= 1.0


def test_gps_bias_model_beats_white_noise_on_correlated_gps():
    """On GPS with a large slow bias, the Gauss-Markov model must not be worse than
    leaving GPS out, while white-noise GPS drags the fused answer off."""
    white = _cfg(gps={"bias": {"enabled": False}})
    biased = FusionConfig()
    wins = 0
    for seed in (2, 3):
        m = synthetic_measurements(
            900,
            seed=seed,
            cfg=biased,
            gps_white_m=0.5,
            gps_bias_m=4.0,
            gps_tau_s=120.0,
            crossview_preset="kitti_cross_area",
        )
        no_gps = _median(smooth(m, biased, use_gps=False, marginals=False).poses, m.truth)
        with_bias = _median(smooth(m, biased, marginals=False).poses, m.truth)
        with_white = _median(smooth(m, white, marginals=False).poses, m.truth)
        assert with_bias <= 1.05 * no_gps, (seed, with_bias, no_gps)
        wins += with_bias < with_white
    assert wins == 2


def test_robust_kernel_resists_gross_failures():
    base = synthetic_measurements(800, seed=4, crossview_preset="kitti_same_area")
    rng = np.random.default_rng(0)
    bad = base.cv_pose.copy()
    idx = rng.choice(bad.shape[0], bad.shape[0] // 10, replace=False)
    bad[idx, :2] += rng.uniform(-20, 20, (idx.size, 2))
    from dataclasses import replace

    corrupted = replace(base, cv_pose=bad)
    res = {}
    for kernel in ("none", "cauchy"):
        cfg = _cfg(crossview={"kernel": kernel})
        res[kernel] = (
            _median(smooth(base, cfg, marginals=False).poses, base.truth),
            _median(smooth(corrupted, cfg, marginals=False).poses, base.truth),
        )
    clean, dirty = res["cauchy"]
    assert dirty <= 1.2 * clean
    assert res["none"][1] > dirty  # without a kernel the failures pull the track off


def test_inlier_marginals_leave_out_the_failures_and_count_the_good_rows_in_full():
    """SolverConfig.marginals: conditioned on the kernel's decision, the marginals are those
    of a Gaussian graph of the inlier rows (the injected failures left out), narrower than
    the kernel-weighted ones and still covering the truth."""
    base = synthetic_measurements(600, seed=5, crossview_preset="kitti_same_area")
    rng = np.random.default_rng(1)
    bad = base.cv_pose.copy()
    idx = rng.choice(bad.shape[0], bad.shape[0] // 10, replace=False)
    bad[idx, :2] += rng.choice([-1.0, 1.0], (idx.size, 2)) * rng.uniform(8, 20, (idx.size, 2))
    from dataclasses import replace

    m = replace(base, cv_pose=bad)
    runs = {mode: smooth(m, _cfg(solver={"marginals": mode})) for mode in ("kernel", "inliers")}
    np.testing.assert_allclose(runs["inliers"].poses, runs["kernel"].poses)  # same answer
    n_out = runs["inliers"].info["marginal_outlier_rows"]
    assert idx.size <= n_out <= idx.size + 0.1 * bad.shape[0]  # the failures, few good rows
    assert "marginal_outlier_rows" not in runs["kernel"].info
    tr = {k: np.trace(r.cov_xy_world(), axis1=1, axis2=2) for k, r in runs.items()}
    assert np.all(tr["inliers"] <= tr["kernel"] * (1 + 1e-6))
    assert np.median(tr["inliers"]) < 0.95 * np.median(tr["kernel"])
    cov = coverage_95(runs["inliers"].poses, runs["inliers"].cov_xy_world(), m.truth)
    assert 0.85 <= cov <= 1.0


def test_unanchored_graph_is_one_clear_error():
    m = synthetic_measurements(50, seed=0, crossview_preset=None).without_gps()
    with pytest.raises(SatfuseError, match="not anchored"):
        smooth(m, FusionConfig())


def test_dead_reckoning_is_the_chained_composition():
    from fusion.graph import dead_reckon
    from sequences.frames import compose, wrap_angle

    rng = np.random.default_rng(4)
    odo = np.column_stack(
        [rng.uniform(0, 2, 3000), rng.normal(0, 0.05, 3000), rng.normal(0, 0.08, 3000)]
    )
    start = np.array([3.0, -2.0, 3.1])  # near pi: the headings wrap many times
    want = np.zeros((3001, 3))
    want[0] = start
    for i in range(3000):
        want[i + 1] = compose(want[i], odo[i])
    got = dead_reckon(odo, start)
    np.testing.assert_allclose(got[:, :2], want[:, :2], atol=1e-8)
    assert np.abs(wrap_angle(got[:, 2] - want[:, 2])).max() < 1e-10
    assert np.all(np.abs(got[:, 2]) <= np.pi)
    np.testing.assert_array_equal(dead_reckon(np.zeros((0, 3))), np.zeros((1, 3)))


def test_a_noise_cache_builds_the_same_graph():
    """The batch keeps each cross-view row's Gaussian between its builds (kernel stages,
    marginals graph): the graphs are the ones built without it."""
    from fusion.graph import build_graph, initial_estimate

    cfg = FusionConfig()
    m = synthetic_measurements(300, seed=3, cfg=cfg)
    init = initial_estimate(m)
    cache: dict = {}
    for kernel in ("huber", "cauchy", "none"):
        plain, values = build_graph(m, cfg, init, crossview_kernel=kernel)
        cached, _ = build_graph(m, cfg, init, crossview_kernel=kernel, noise_cache=cache)
        assert cached.size() == plain.size()
        assert cached.error(values) == pytest.approx(plain.error(values), rel=1e-12)
    assert len(cache) == m.cv_frame.size
