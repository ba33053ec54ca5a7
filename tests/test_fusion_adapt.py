"""The batch's covariance at the drive's own cross-view noise level (``crossview.adapt``).

Rows whose errors are drawn at a known multiple of their claimed sigma: the residual
variance factor, taken relative to a drive whose rows err as claimed, reads that
multiple back without the truth; where it is above 1 the reported ellipses widen and
hold the truth again, the answer unchanged; where it is below 1 nothing changes.
"""

from __future__ import annotations

import numpy as np
import pytest

from fusion.adapt import residual_variance_factors, widened
from fusion.config import AxisScale, FusionConfig
from fusion.inputs import _replace
from fusion.metrics import CHI2_1DOF_MEDIAN
from fusion.smoother import smooth
from fusion.synthetic import synthetic_measurements
from sequences.frames import rot2, wrap_angle

CLAIM_SIGMA = np.array([1.2, 0.4, 0.01])  # longitudinal, lateral, yaw (m, m, rad)
CHI2_2DOF_95 = 5.991464547107979


def _cfg(reference=1.0, enabled=True) -> FusionConfig:
    base = FusionConfig()
    cv = base.crossview.model_copy(
        update={
            "error_correlation_s": 0.0,  # white rows: the model is exactly right at 1x
            "adapt": base.crossview.adapt.model_copy(
                update={"enabled": enabled, "reference": reference}
            ),
        }
    )
    return base.model_copy(update={"crossview": cv})


def _axes(v) -> AxisScale:
    return AxisScale(**dict(zip(("longitudinal", "lateral", "yaw"), v, strict=True)))


def _drive(seed: int, err_mult: float, every: int = 1, n: int = 600):
    """A synthetic drive whose cross-view rows claim ``CLAIM_SIGMA`` and err
    ``err_mult`` times that, white, in the true vehicle frame."""
    m = synthetic_measurements(n, seed, _cfg(), crossview_preset=None)
    rng = np.random.default_rng(seed + 1000)
    frame = np.arange(0, n, every)
    t = m.truth[frame]
    e = rng.normal(size=(frame.size, 3)) * CLAIM_SIGMA * err_mult
    pose = np.column_stack(
        [
            t[:, :2] + np.einsum("nij,nj->ni", rot2(t[:, 2]), e[:, :2]),
            wrap_angle(t[:, 2] + e[:, 2]),
        ]
    )
    R = np.zeros((frame.size, 3, 3))
    R[:, :2, :2] = rot2(pose[:, 2])
    R[:, 2, 2] = 1.0
    cov = R @ np.diag(CLAIM_SIGMA**2) @ np.swapaxes(R, 1, 2)
    return _replace(m, cv_frame=frame, cv_pose=pose, cv_cov=cov, cv_score=np.ones(frame.size))


def _share_95(m, res) -> float:
    e = res.poses[:, :2] - m.truth[:, :2]
    d2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(res.cov_xy_world()), e)
    return float(np.mean(d2 <= CHI2_2DOF_95))


@pytest.fixture(scope="module")
def reference():
    """The residual factors of a drive whose rows err as claimed (what a fit measures)."""
    m = _drive(1, 1.0)
    info = smooth(m, _cfg()).info["crossview_adapt"]
    return np.array(info["residual_factors"])


def test_residual_factor_reads_the_rows_error_level(reference):
    # Where the rows err as claimed the factor sits near 1 on the position axes: their
    # residuals are what R - P says (white rows, no tail).
    assert np.all((reference[:2] > 0.6) & (reference[:2] < 1.4))
    m = _drive(2, 2.0)  # rows erring twice their claimed sigma: variance ratio 4
    cfg = _cfg(_axes(reference))
    plain = smooth(m, _cfg(enabled=False))
    adapted = smooth(m, cfg)
    info = adapted.info["crossview_adapt"]
    ratio = np.array(info["ratio"])
    assert np.all((ratio[:2] > 2.5) & (ratio[:2] < 6.5)), ratio
    np.testing.assert_allclose(info["applied"], ratio)
    # The answer is the fitted model's; only its covariance widens, and holds the truth.
    np.testing.assert_array_equal(adapted.poses, plain.poses)
    assert np.all(
        np.trace(adapted.cov_xy_world(), axis1=1, axis2=2)
        > np.trace(plain.cov_xy_world(), axis1=1, axis2=2)
    )
    before, after = _share_95(m, plain), _share_95(m, adapted)
    assert before < 0.85 and after >= 0.88, (before, after)


def test_rows_better_than_claimed_keep_the_fitted_covariance(reference):
    m = _drive(3, 0.5)
    cfg = _cfg(_axes(reference))
    plain = smooth(m, _cfg(enabled=False))
    adapted = smooth(m, cfg)
    info = adapted.info["crossview_adapt"]
    assert np.all(np.array(info["ratio"])[:2] < 0.6)
    assert info["applied"] == [1.0, 1.0, 1.0]
    np.testing.assert_array_equal(adapted.cov_body, plain.cov_body)


def test_too_few_rows_leave_the_covariance_alone():
    m = _drive(4, 2.0, every=15)  # 40 rows, below min_rows 50
    plain = smooth(m, _cfg(enabled=False))
    adapted = smooth(m, _cfg())
    info = adapted.info["crossview_adapt"]
    assert info["ratio"] is None and info["rows"] <= 40  # the accepted ones
    np.testing.assert_array_equal(adapted.cov_body, plain.cov_body)


def test_residual_factor_by_hand():
    """Two rows on two poses: the factor is the median ratio over chi-square's median, the
    redundancy floored at MIN_REDUNDANCY of the row's variance."""
    m = _drive(5, 1.0, n=10)
    m = _replace(
        m,
        cv_frame=np.array([2, 5]),
        cv_pose=np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]),
        cv_cov=np.array([np.diag([4.0, 1.0, 1e-4])] * 2),
        cv_score=np.ones(2),
    )
    poses = np.zeros((10, 3))
    poses[2] = [1.0, 0.5, 0.01]
    poses[5] = [10.0 - 2.0, 0.0, 0.0]
    cov_body = np.array([np.diag([1.0, 0.99, 0.5e-4])] * 10)
    f = residual_variance_factors(m, poses, cov_body, np.array([True, True]))
    lon = np.median([1.0 / 3.0, 4.0 / 3.0])
    lat = np.median([0.25 / 0.05, 0.0])
    yaw = np.median([1e-4 / 0.5e-4, 0.0])
    np.testing.assert_allclose(f, np.array([lon, lat, yaw]) / CHI2_1DOF_MEDIAN, rtol=1e-6)
    np.testing.assert_array_equal(widened(np.array([0.5, 2.0, np.nan])), [1.0, 2.0, 1.0])


def test_adapt_and_the_offset_exclude_each_other():
    from pydantic import ValidationError

    cv = FusionConfig().crossview.model_dump()
    cv["adapt"]["enabled"] = True
    cv["bias"]["enabled"] = True
    cv["error_model"] = "inflate"
    with pytest.raises(ValidationError, match="crossview.adapt"):
        type(FusionConfig().crossview).model_validate(cv)


def test_metrics_carry_the_ratio_and_the_schema_checks_it(reference):
    from fusion.compare import compare_methods, comparison_metrics
    from fusion.metrics import check_schema

    m = _drive(6, 2.0, n=300)
    cfg = _cfg(_axes(reference))
    comp = compare_methods(m, cfg, methods=("fused_batch",))
    met = comparison_metrics(m, comp)
    assert met["crossview_adapt"]["rows"] > 200 and len(met["crossview_adapt"]["ratio"]) == 3
    assert check_schema(met) == []
    met["crossview_adapt"]["applied"] = [1.0]
    assert check_schema(met) == ["crossview_adapt.applied: not three numbers"]
