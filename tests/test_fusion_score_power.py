"""A cross-view row's variance that follows its score (``crossview.score_power``).

The graph's covariance of a row scored below ``score_ref`` is wider by the fitted power of
the ratio, per axis in the vehicle frame; ``fit-noise`` finds that power from rows whose
error spread follows their score, and finds none where the score says nothing.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from fusion.config import SCORE_RATIO_CLIP, AxisScorePower, load_fusion_config
from fusion.inputs import crossview_graph_cov
from fusion.noise_fit import fit_noise
from fusion.noise_fit.crossview import _fit_power
from fusion.synthetic import random_drive
from sequences.errors import InputError
from sequences.frames import cov_world_to_body, rot2, wrap_angle
from sequences.kitti_raw import open_drive
from sequences.sensors import GpsPreset, OdometryPreset, simulate_gps, simulate_odometry
from sequences.sidecars import (
    crossview_rows_from_enu,
    write_crossview_csv,
    write_gps_csv,
    write_odometry_csv,
)
from tests.drive_fixtures import DATUM, write_drive

Q_TRUE = np.array([1.5, 0.7, 0.0])  # longitudinal, lateral, yaw
SIGMA = np.array([1.5, 0.4, 0.02])  # error sigma of a row scored at the reference
REF = 0.0125


def _cfg(q, ref=REF, power=0.0):
    base = load_fusion_config("default")
    cv = base.crossview.model_copy(
        update={
            "cov_scale": 1.0,
            "cov_power": power,
            "claim_correlation": 1.0,
            "score_power": AxisScorePower(longitudinal=q[0], lateral=q[1], yaw=q[2]),
            "score_ref": ref,
        }
    )
    return base.model_copy(update={"crossview": cv})


def test_graph_covariance_follows_the_score_per_vehicle_axis():
    cfg = _cfg([1.0, 0.5, 2.0], power=1.0)
    yaw = np.array([0.3, 0.3, 0.3, 0.3])
    claim_body = np.diag([4.0, 1.0, 1e-3])
    R = np.eye(3)
    R[:2, :2] = rot2(0.3)
    claim = np.broadcast_to(R @ claim_body @ R.T, (4, 3, 3)).copy()
    score = np.array([REF, REF / 2, 0.0, REF * 4])
    body = cov_world_to_body(crossview_graph_cov(claim, cfg, yaw, score), yaw)
    var = np.diagonal(body, axis1=1, axis2=2)
    floor = np.array([cfg.crossview.min_sigma_m] * 2 + [cfg.crossview.min_sigma_yaw_rad]) ** 2
    core = var - floor
    np.testing.assert_allclose(core[0], np.diag(claim_body), rtol=1e-9)
    np.testing.assert_allclose(core[1] / core[0], [2.0, 2.0**0.5, 4.0], rtol=1e-9)
    # A row scored 0 is clipped, not infinitely uncertain.
    np.testing.assert_allclose(
        core[2] / core[0], SCORE_RATIO_CLIP ** np.array([1.0, 0.5, 2.0]), rtol=1e-9
    )
    np.testing.assert_allclose(core[3] / core[0], 4.0 ** -np.array([1.0, 0.5, 2.0]), rtol=1e-9)
    # Without the score the graph refuses rather than guessing one.
    with pytest.raises(ValueError, match="score"):
        crossview_graph_cov(claim, cfg, yaw)
    # With every power 0 the score is not needed and changes nothing.
    plain = _cfg([0.0, 0.0, 0.0], power=1.0)
    np.testing.assert_allclose(
        crossview_graph_cov(claim, plain, yaw), crossview_graph_cov(claim, plain, yaw, score)
    )


@pytest.mark.parametrize("bad", [{"score_power": 4.5}, {"score_ref": 0.0}, {"score_ref": 1.5}])
def test_config_refuses_out_of_range_score_terms(bad):
    data = load_fusion_config("default").crossview.model_dump()
    data.update(bad)
    with pytest.raises(ValidationError):
        type(load_fusion_config("default").crossview).model_validate(data)


def test_likelihood_grid_finds_the_claim_and_score_powers():
    rng = np.random.default_rng(3)
    n = 6000
    claim = np.exp(rng.normal(0.0, 0.8, n))  # claimed variances spread over a factor ~20
    rel = np.exp(rng.normal(0.0, 0.5, n))  # score / reference
    e = rng.normal(size=n) * np.sqrt(0.3 * claim**0.5 * rel**-1.5)
    (p, q), nll = _fit_power(e**2, claim, 1e-6, rel, score=True)
    assert p == pytest.approx(0.5, abs=0.1)
    assert q == pytest.approx(1.5, abs=0.2)
    assert nll[(p, q)] < min(v for (_, qq), v in nll.items() if qq == 0.0) - 100
    # A score unrelated to the error: no power (the grid's 0 or close to it).
    e0 = rng.normal(size=n) * np.sqrt(0.3 * claim**0.5)
    (p0, q0), _ = _fit_power(e0**2, claim, 1e-6, rel, score=True)
    assert p0 == pytest.approx(0.5, abs=0.1)
    assert q0 <= 0.2
    (_, q_off), grid = _fit_power(e**2, claim, 1e-6, rel, score=False)
    assert q_off == 0.0 and {qq for _, qq in grid} == {0.0}


def _drive_with_scored_rows(root, seed, n=2500):
    """A drive whose cross-view errors (white, constant claim) have a spread that follows
    the row's score: sigma_a * (score / REF) ** (-Q_TRUE_a / 2)."""
    _, poses = random_drive(n, seed)
    path = write_drive(root / f"drive{seed}", poses)
    d = open_drive(path)
    t, truth = d.t_s, d.poses_enu()
    rng = np.random.default_rng(seed + 100)
    rel = np.exp(rng.normal(0.0, 0.5, n))
    e = rng.normal(size=(n, 3)) * SIGMA * rel[:, None] ** (-Q_TRUE / 2)
    est = np.column_stack(
        [
            truth[:, :2] + np.einsum("nij,nj->ni", rot2(truth[:, 2]), e[:, :2]),
            wrap_angle(truth[:, 2] + e[:, 2]),
        ]
    )
    R = np.zeros((n, 3, 3))
    R[:, :2, :2] = rot2(truth[:, 2])
    R[:, 2, 2] = 1.0
    cov = R @ np.diag((2.0 * SIGMA) ** 2) @ np.swapaxes(R, 1, 2)
    write_crossview_csv(
        path / "crossview.csv", crossview_rows_from_enu(t, est, cov, REF * rel, DATUM)
    )
    gps = GpsPreset(
        name="t",
        rate_hz=1.0,
        white_sigma_m=1.0,
        bias_sigma_m=1.0,
        bias_tau_s=5.0,
        reported_sigma_h_m=1.5,
    )
    fixes = simulate_gps(t, np.column_stack([truth[:, :2], np.zeros(n)]), DATUM, gps, seed).fixes
    write_gps_csv(path / "gps.csv", fixes)
    odo = OdometryPreset(
        name="t",
        speed_scale_sigma=0.01,
        speed_noise_mps=0.05,
        yaw_rate_bias_sigma_radps=0.001,
        yaw_rate_noise_radps=0.005,
    )
    write_odometry_csv(path / "odometry.csv", simulate_odometry(t, truth, odo, seed).rows)
    return path


def test_fit_noise_writes_the_score_power_and_the_graph_uses_it(tmp_path):
    drives = [_drive_with_scored_rows(tmp_path, s) for s in (0, 1)]
    base = load_fusion_config("default")
    cfg, fig = fit_noise(
        drives, base, name="scored", command="test", date_utc="2026-01-01T00:00:00Z"
    )
    cv = cfg.crossview
    np.testing.assert_allclose(cv.score_power_body(), Q_TRUE, atol=0.25)
    assert cv.score_ref == pytest.approx(REF, rel=0.05)  # the rows' median score
    # The scale is the variance of a row scored at the reference (constant claim 2 sigma).
    np.testing.assert_allclose(cv.cov_scale_body(), 0.25, rtol=0.2)
    sp = fig["crossview"]["score_power"]
    assert all(
        fig["crossview"]["cov_power"]["neg_log_likelihood"][a]
        < sp["neg_log_likelihood_without_score"][a] - 50
        for a in ("longitudinal", "lateral")
    )
    # Turned off, the fit writes no score term.
    off, _ = fit_noise(
        drives,
        base,
        name="plain",
        command="test",
        date_utc="2026-01-01T00:00:00Z",
        score_power=False,
    )
    assert np.all(off.crossview.score_power_body() == 0.0) and off.crossview.score_ref == 1.0


def test_fit_refuses_rows_scored_zero(tmp_path):
    path = _drive_with_scored_rows(tmp_path, 5, n=600)
    from sequences.sidecars import read_crossview_csv

    rows = read_crossview_csv(path / "crossview.csv")
    zero = type(rows)(
        rows.t_s, rows.lat_deg, rows.lon_deg, rows.yaw_rad, rows.cov_enyaw, np.zeros(len(rows))
    )
    write_crossview_csv(path / "crossview.csv", zero)
    base = load_fusion_config("default")
    with pytest.raises(InputError, match="median score is 0.*--no-score-power"):
        fit_noise([path], base, command="test")
    cfg, _ = fit_noise([path], base, command="test", score_power=False)
    assert np.all(cfg.crossview.score_power_body() == 0.0)


def test_fit_without_enough_accepted_rows_leaves_adapt_off(tmp_path):
    path = _drive_with_scored_rows(tmp_path, 7, n=600)
    base = load_fusion_config("default")
    cv = base.crossview.model_copy(
        update={"adapt": base.crossview.adapt.model_copy(update={"min_rows": 5000})}
    )
    cfg, fig = fit_noise([path], base.model_copy(update={"crossview": cv}), command="test")
    assert not cfg.crossview.adapt.enabled
    ad = fig["crossview"]["adapt"]
    assert ad["value"] is None and ad["per_drive"][0]["rows"] < 5000
    assert "residual_factors" not in ad["per_drive"][0]
