"""metrics.json: schema, units, coverage."""

from __future__ import annotations

import json

import numpy as np

from fusion.metrics import (
    build_metrics,
    check_schema,
    coverage_95,
    error_correlation_s,
    method_metrics,
    write_metrics,
)
from sequences.frames import Datum


def test_metrics_schema_and_values(tmp_path):
    n = 400
    rng = np.random.default_rng(0)
    truth = np.column_stack([np.arange(n) * 1.0, np.zeros(n), np.zeros(n)])  # driving east
    est = truth.copy()
    est[:, 0] += 0.5  # 0.5 m longitudinal error
    est[:, 1] += 2.0  # 2 m lateral (left)
    est[:, 2] += np.radians(2.0)
    cov = np.tile(np.diag([1.0, 1.0])[None], (n, 1, 1))
    gps = truth + np.column_stack([rng.normal(0, 1, (n, 2)), np.zeros(n)])
    gps[::7] = np.nan  # frames without an estimate are left out
    met = build_metrics("d", truth, {"fused_batch": (est, cov), "gps": (gps, None)},
                        np.array([1.0, 2.0, 3.0]), 0.5, Datum(49.0, 8.4, 100.0))  # fmt: skip
    assert check_schema(met) == []
    fb = met["methods"]["fused_batch"]
    assert abs(fb["lateral_error_m"]["median"] - 2.0) < 1e-9
    assert abs(fb["longitudinal_error_m"]["median"] - 0.5) < 1e-9
    assert abs(fb["position_error_m"]["median"] - np.hypot(2.0, 0.5)) < 1e-6
    assert fb["lateral_recall"] == {"1m": 0.0, "3m": 1.0, "5m": 1.0}
    assert fb["longitudinal_recall"]["1m"] == 1.0
    assert abs(fb["yaw_error_deg"]["mean"] - 2.0) < 1e-6
    assert fb["yaw_recall"] == {"1deg": 0.0, "3deg": 1.0, "5deg": 1.0}
    assert "coverage_95" not in met["methods"]["gps"]
    assert met["frames"] == n and abs(met["distance_m"] - (n - 1)) < 1e-9
    assert met["timing"]["isam2_step_ms"]["p50"] == 2.0
    path = tmp_path / "metrics.json"
    write_metrics(path, met)
    assert check_schema(json.loads(path.read_text())) == []


def test_schema_check_catches_problems():
    met = build_metrics("d", np.zeros((3, 3)), {"fused_batch": (np.zeros((3, 3)), None)},
                        np.zeros(0), 0.0)  # fmt: skip
    met["methods"]["fused_batch"]["lateral_recall"]["1m"] = 1.5
    met["methods"]["bogus"] = met["methods"]["fused_batch"]
    problems = check_schema(met)
    assert any("outside [0, 1]" in p for p in problems)
    assert any("bogus" in p for p in problems)


def test_coverage_95_of_a_consistent_gaussian():
    rng = np.random.default_rng(1)
    n = 20000
    A = np.array([[2.0, 0.0], [0.7, 0.5]])
    cov = np.tile((A @ A.T)[None], (n, 1, 1))
    err = rng.normal(size=(n, 2)) @ A.T
    truth = np.zeros((n, 3))
    est = np.column_stack([err, np.zeros(n)])
    assert abs(coverage_95(est, cov, truth) - 0.95) < 0.01
    m = method_metrics(est, truth, cov * 0.25)  # overconfident by 2x in sigma
    assert m["coverage_95"] < 0.6


def test_error_correlation_time_of_an_ar1_sequence_with_gaps():
    """An AR(1) error of correlation time tau at 10 Hz, a fifth of its rows missing."""
    rng = np.random.default_rng(3)
    dt, tau, n = 0.1, 1.2, 40000
    rho = np.exp(-dt / tau)
    e = np.zeros(n)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + np.sqrt(1 - rho**2) * rng.normal()
    e += 5.0  # a bias is not correlation
    e[rng.random(n) < 0.2] = np.nan
    assert abs(error_correlation_s(e, dt) - tau) < 0.1 * tau
    assert error_correlation_s(rng.normal(size=5000), dt) <= dt  # white: within one frame
    assert np.isnan(error_correlation_s(np.array([1.0, np.nan]), dt))
