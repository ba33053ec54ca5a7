"""How a cross-view row's claimed covariance becomes the graph's (``crossview.cov_power``,
``crossview.claim_correlation``), and how ``fit-noise`` fits both from drives whose errors
follow their claims, or do not."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.config import FusionConfig, load_fusion_config
from fusion.inputs import crossview_graph_cov, inflate_vehicle_axes
from fusion.noise_fit import DriveSource, fit_noise
from fusion.noise_fit.crossview import _best_on_grid, _fit_power
from sequences.config import parse_config
from sequences.frames import cov_world_to_body, rot2
from sequences.sidecars import read_crossview_csv, write_crossview_csv
from tests.test_fusion_noise_fit import make_drive


def _cfg(**crossview) -> FusionConfig:
    d = load_fusion_config("default").model_dump(mode="json")
    d["crossview"].update(crossview)
    return parse_config(d, FusionConfig, source="test")


def _random_claims(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """World-frame claims with a strong lateral-yaw coupling (as the network's solve gives)
    and their headings."""
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-np.pi, np.pi, n)
    A = rng.normal(size=(n, 3, 3)) * np.array([1.0, 2.0, 0.05])[None, :, None]
    body = A @ np.swapaxes(A, 1, 2) + np.diag([0.1, 0.1, 1e-4])
    R = np.zeros((n, 3, 3))
    R[:, :2, :2] = rot2(yaw)
    R[:, 2, 2] = 1.0
    return R @ body @ np.swapaxes(R, 1, 2), yaw


def _floor(cfg: FusionConfig) -> np.ndarray:
    c = cfg.crossview
    return np.diag([c.min_sigma_m**2, c.min_sigma_m**2, c.min_sigma_yaw_rad**2])


def test_power_one_and_full_correlation_are_the_plain_scale():
    cov, yaw = _random_claims(50, 0)
    scale = {"longitudinal": 0.5, "lateral": 2.0, "yaw": 0.1}
    got = crossview_graph_cov(cov, _cfg(cov_scale=scale), yaw)
    want = inflate_vehicle_axes(cov, yaw, [0.5, 2.0, 0.1]) + _floor(_cfg())
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def test_power_zero_gives_every_row_one_variance_and_keeps_the_correlation():
    cov, yaw = _random_claims(50, 1)
    cfg = _cfg(
        cov_scale={"longitudinal": 0.5, "lateral": 0.3, "yaw": 4e-4},
        cov_power={"longitudinal": 1.0, "lateral": 0.0, "yaw": 0.0},
    )
    body = cov_world_to_body(crossview_graph_cov(cov, cfg, yaw) - _floor(cfg), yaw)
    claim = cov_world_to_body(cov, yaw)
    np.testing.assert_allclose(body[:, 1, 1], 0.3, rtol=1e-10)
    np.testing.assert_allclose(body[:, 2, 2], 4e-4, rtol=1e-10)
    np.testing.assert_allclose(body[:, 0, 0], 0.5 * claim[:, 0, 0], rtol=1e-10)

    def rho(S, a, b):
        return S[:, a, b] / np.sqrt(S[:, a, a] * S[:, b, b])

    for a, b in ((0, 1), (0, 2), (1, 2)):
        np.testing.assert_allclose(rho(body, a, b), rho(claim, a, b), atol=1e-10)
    assert np.all(np.linalg.eigvalsh(body) > 0)


def test_claim_correlation_scales_the_coefficients():
    cov, yaw = _random_claims(50, 2)
    half = cov_world_to_body(crossview_graph_cov(cov, _cfg(claim_correlation=0.5), yaw), yaw)
    none = cov_world_to_body(crossview_graph_cov(cov, _cfg(claim_correlation=0.0), yaw), yaw)
    claim = cov_world_to_body(cov, yaw)
    fl = np.diag(_floor(_cfg()))
    np.testing.assert_allclose(
        np.diagonal(half, axis1=1, axis2=2), np.diagonal(claim, axis1=1, axis2=2) + fl
    )
    np.testing.assert_allclose(half[:, 1, 2], 0.5 * claim[:, 1, 2], rtol=1e-10)
    off = ~np.eye(3, dtype=bool)
    assert np.abs(none[:, off]).max() < 1e-12


def test_power_fit_tells_a_telling_claim_from_a_silent_one():
    rng = np.random.default_rng(3)
    c = 10.0 ** rng.uniform(-2, 1, 4000)  # claimed variances over three decades
    telling = rng.normal(size=c.size) * np.sqrt(0.3 * c)
    silent = rng.normal(size=c.size) * 0.5
    one = np.ones(c.size)  # every row scored alike: the claim's power alone
    (p_t, _), nll_t = _fit_power(telling**2, c, 1e-6, one, score=False)
    (p_s, _), nll_s = _fit_power(silent**2, c, 1e-6, one, score=False)
    assert p_t >= 0.9 and p_s <= 0.1
    assert nll_t[(1.0, 0.0)] < nll_t[(0.0, 0.0)] - 100
    assert nll_s[(0.0, 0.0)] < nll_s[(1.0, 0.0)] - 100


def test_grid_ties_keep_the_claim():
    assert _best_on_grid({0.0: 5.0, 0.5: 5.0, 1.0: 5.0 + 1e-9}) == 1.0
    assert _best_on_grid({0.0: 4.0, 0.5: 5.0, 1.0: 5.0}) == 0.0


def _scramble_claims(path, seed: int) -> None:
    """Each row's claimed covariance times a random factor of 0.03-30: the claims' sizes
    then say nothing of the errors, which are unchanged."""
    rows = read_crossview_csv(path / "crossview.csv")
    f = 10.0 ** np.random.default_rng(seed).uniform(-1.5, 1.5, len(rows))
    write_crossview_csv(
        path / "crossview.csv",
        type(rows)(
            rows.t_s,
            rows.lat_deg,
            rows.lon_deg,
            rows.yaw_rad,
            rows.cov_enyaw * f[:, None, None],
            rows.score,
        ),
    )


@pytest.mark.slow
def test_fit_drops_a_claim_that_says_nothing(tmp_path):
    paths = []
    for seed in (0, 1):
        path, *_ = make_drive(tmp_path, 1500, seed)
        _scramble_claims(path, 10 + seed)
        paths.append(path)
    cfg, fig = fit_noise(
        [DriveSource(p) for p in paths],
        load_fusion_config("default"),
        date_utc="2026-01-01T00:00:00Z",
    )
    c = cfg.crossview
    assert np.all(c.cov_power_body() <= 0.15), c.cov_power_body()
    # With the claim gone, the scale is the errors' own variance (the simulated 2.0 m,
    # 0.6 m, 1 deg), within the estimator's spread over 2 x 1500 correlated rows.
    np.testing.assert_allclose(np.sqrt(c.cov_scale_body()), [2.0, 0.6, np.radians(1.0)], rtol=0.15)
    nll = fig["crossview"]["cov_power"]
    for a in ("longitudinal", "lateral", "yaw"):
        assert nll["neg_log_likelihood"][a] < nll["neg_log_likelihood_at_1"][a]


def test_the_keys_default_to_the_claim_and_refuse_out_of_range_values():
    from sequences.errors import ConfigError

    c = load_fusion_config("default").crossview
    assert np.all(c.cov_power_body() == 1.0) and c.claim_correlation == 1.0
    for bad in (
        {"cov_power": 1.5},
        {"cov_power": {"longitudinal": -0.1, "lateral": 0, "yaw": 0}},
        {"claim_correlation": 2.0},
    ):
        with pytest.raises(ConfigError):
            _cfg(**bad)
