"""The online lags against the batch solve of only the data received by then."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from fusion.compare import compare_methods, comparison_metrics
from fusion.config import FusionConfig
from fusion.lag_check import batch_so_far, lag_check_lines
from fusion.metrics import check_schema
from fusion.smoother import smooth
from fusion.synthetic import synthetic_measurements


def test_up_to_keeps_exactly_what_was_received_by_then():
    m = synthetic_measurements(120, seed=2)
    t_cut = float(m.t_s[50]) + 0.5 * float(m.t_s[51] - m.t_s[50])
    u = m.up_to(t_cut)
    assert u.n_frames == 51 and u.odo_T.shape[0] == 50
    assert (u.cv_frame < 51).all() and u.cv_frame.size == int((m.cv_frame < 51).sum())
    # A fix whose own time is after the cut is not received yet, whatever frame it joins.
    assert (u.gps_t <= t_cut).all()
    assert u.gps_t.size == int(((m.gps_frame < 51) & (m.gps_t <= t_cut)).sum())
    assert u.truth.shape == (51, 3)
    assert m.up_to(float(m.t_s[-1]) + 10.0).n_frames == m.n_frames


def test_the_batch_so_far_ignores_later_data_and_meets_the_batch_at_the_end():
    cfg = FusionConfig()
    m = synthetic_measurements(200, seed=3, cfg=cfg)
    every = 60
    b = batch_so_far(m, cfg, [0.0, 1000.0], every)
    assert b.frames.tolist() == [60, 120, 180]
    # Lag 0 at frame 60 is the batch of the first 61 frames, untouched by what comes later:
    # push every later cross-view row 50 m away and the answer stays the same.
    later = m.cv_frame > 60
    moved = m.cv_pose.copy()
    moved[later, 0] += 50.0
    b2 = batch_so_far(replace(m, cv_pose=moved), cfg, [0.0], every)
    np.testing.assert_allclose(b2.poses[0.0][0], b.poses[0.0][0], atol=1e-9)
    assert not np.allclose(b2.poses[0.0][1], b.poses[0.0][1], atol=1e-3)
    # A lag past the drive's end is the whole drive's batch.
    full = smooth(m, cfg)
    np.testing.assert_allclose(b.poses[1000.0], full.poses[b.frames], atol=1e-9)
    np.testing.assert_allclose(b.cov[1000.0], full.cov_world()[b.frames], atol=1e-9)
    with pytest.raises(ValueError):
        batch_so_far(m, cfg, [0.0], 0)


def test_compare_reports_the_batch_so_far_beside_the_online_answers():
    base = FusionConfig()
    cfg = base.model_copy(update={"isam2": base.isam2.model_copy(update={"output_lags_s": [2.0]})})
    m = synthetic_measurements(150, seed=4, cfg=cfg)
    comp = compare_methods(m, cfg, methods=("fused_batch", "fused_isam2"), lag_check_every=50)
    met = comparison_metrics(m, comp)
    block = met["lag_check"]
    assert block["frames"] == 2 and set(block["lags_s"]) == {"0", "2"}
    lag0 = block["lags_s"]["0"]
    assert lag0["online_method"] == "fused_isam2"
    assert block["lags_s"]["2"]["online_method"] == "fused_isam2_lag2s"
    for e in (lag0["online"], lag0["batch_so_far"], block["fused_batch"]):
        assert np.isfinite(e["position_error_m"]["median"]) and "coverage_95" in e
    json.dumps(block)  # metrics.json takes it as it is
    assert check_schema(met) == []
    del block["lags_s"]["0"]["online"]["position_error_m"]["p95"]
    assert check_schema(met) == [
        "lag_check.lags_s.0.online.position_error_m: keys differ from "
        "['mean', 'median', 'p95', 'rmse']"
    ]
    lines = lag_check_lines(block)
    assert lines[0].startswith("## ") and sum(ln.startswith("| 0 |") for ln in lines) == 1


def test_a_bad_frame_step_is_one_line(tmp_path):
    from fusion.commands import DriveInputs, compare_drive
    from sequences.errors import ConfigError

    with pytest.raises(ConfigError, match="--lag-check takes a frame step of at least 1, got 0"):
        compare_drive(DriveInputs(tmp_path / "drive"), tmp_path / "out", lag_check_every=0)
    assert not (tmp_path / "out").exists()
