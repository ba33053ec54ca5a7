"""Online tracking: iSAM2 against the batch answer, late and fixed-lag measurements, and
the measurement-by-measurement API."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fusion.config import FusionConfig
from fusion.feed import MeasurementFeed
from fusion.metrics import per_frame_errors
from fusion.replay import replay
from fusion.smoother import smooth
from fusion.synthetic import synthetic_measurements
from fusion.tracker import Tracker
from sequences.errors import SatfuseError
from sequences.frames import wrap_angle


def _median(p, truth):
    return float(np.median(per_frame_errors(p, truth)["position"]))


def _cfg(gate: bool = True, **isam2) -> FusionConfig:
    d = FusionConfig().model_dump()
    d["isam2"]["crossview_gate"]["enabled"] = gate
    d["isam2"].update(isam2)
    return FusionConfig.model_validate(d, strict=False)


def test_isam2_final_matches_batch_and_filter_is_close():
    cfg = _cfg(gate=False)  # the gate leaves rows out that the batch keeps
    m = synthetic_measurements(600, seed=5, cfg=cfg)
    batch = smooth(m, cfg, marginals=False)
    tr = replay(m, cfg)
    d = np.hypot(*(tr.final_poses[:, :2] - batch.poses[:, :2]).T)
    assert np.median(d) < 0.05 and d.max() < 0.5
    med_b, med_f = _median(batch.poses, m.truth), _median(tr.filter_poses, m.truth)
    assert med_b <= med_f <= 2.5 * med_b  # filtering sees only the past
    assert tr.step_ms.shape == (600,) and np.all(tr.step_ms > 0)
    assert tr.filter_cov_xy is not None and np.all(np.linalg.eigvalsh(tr.filter_cov_xy) > 0)


def test_late_crossview_goes_to_the_right_frame():
    cfg = FusionConfig()
    m = synthetic_measurements(300, seed=6, cfg=cfg)
    on_time = replay(m, cfg, latency_frames=0, covariance=False)
    late = replay(m, cfg, latency_frames=8, covariance=False)
    # Same factors in the end, so the same final answer...
    d = np.hypot(*(late.final_poses[:, :2] - on_time.final_poses[:, :2]).T)
    assert np.median(d) < 0.05
    # ...while the filtering answer of each frame lacked its own cross-view result.
    assert _median(late.filter_poses, m.truth) > _median(on_time.filter_poses, m.truth)


def test_fixed_lag_drops_rows_older_than_the_lag():
    cfg = FusionConfig()
    m = synthetic_measurements(300, seed=7, cfg=cfg)
    tr = replay(m, cfg, latency_frames=30, fixed_lag_s=2.0, covariance=False)  # 3 s late
    assert any("older than the fixed lag" in ln for ln in tr.drops.lines())
    ok = replay(m, cfg, latency_frames=5, fixed_lag_s=2.0, covariance=False)
    assert not any("older than the fixed lag" in ln for ln in ok.drops.lines())
    assert np.isnan(ok.final_poses[0]).all()  # marginalized out of the window
    assert _median(ok.filter_poses, m.truth) < 1.5


def test_tracker_fed_measurement_by_measurement():
    """Speed/yaw-rate samples, GPS and a late cross-view pose in arbitrary interleaving."""
    cfg = FusionConfig()
    tr = Tracker(cfg)
    t0, v, w = 1.3e9, 10.0, 0.05
    truth = []
    for i in range(60):
        t = t0 + 0.1 * i
        tr.add_odometry(t - 0.05, v, w)
        tr.add_odometry(t, v, w)
        yaw = w * 0.1 * i
        R = v / w
        truth.append([R * np.sin(yaw), R * (1 - np.cos(yaw)), yaw])
        tr.add_frame(t, initial=np.zeros(3) if i == 0 else None)
        if i % 10 == 3:
            tr.add_gps(t + 0.03, np.array(truth[-1][:2]) + [0.3, -0.2], 1.0)
        if i >= 2:
            j = i - 2  # two frames late
            tr.add_crossview(t0 + 0.1 * j, np.array(truth[j]), np.diag([0.25, 0.25, 1e-4]))
        tr.update()
    pose, cov = tr.estimate(covariance=True)
    assert np.hypot(*(pose[:2] - truth[-1][:2])) < 0.5
    assert abs(pose[2] - truth[-1][2]) < 0.02
    assert cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(cov) > 0)
    # The past frame that received the late pose is pulled onto it.
    p_past, _ = tr.estimate(30)
    assert np.hypot(*(p_past[:2] - truth[30][:2])) < 0.3


def test_exact_ar1_chain_mode_online_matches_batch():
    """The exact AR(1) chain of cross-view errors (pair factors, unary replaced online)."""
    d = FusionConfig().model_dump()
    d["crossview"]["error_model"] = "ar1_chain"
    d["isam2"]["crossview_gate"]["enabled"] = False  # the batch keeps every row
    cfg = FusionConfig.model_validate(d, strict=False)
    m = synthetic_measurements(400, seed=10, cfg=cfg)
    batch = smooth(m, cfg, marginals=False)
    tr = replay(m, cfg, covariance=False)
    d = np.hypot(*(tr.final_poses[:, :2] - batch.poses[:, :2]).T)
    assert np.median(d) < 0.05
    assert _median(batch.poses, m.truth) < 0.6


def test_filtering_answer_is_the_batch_answer_of_the_data_so_far():
    """GPS bias chain (the newest epoch at its chain-end weight at once) and odometry: the
    estimate of frame i right after frame i equals smoothing frames 0..i (relinearizing
    every variable, so iSAM2's linearization points are not what differs)."""
    cfg = _cfg(gate=False, relinearize_threshold=1e-4)
    m = synthetic_measurements(320, seed=12, cfg=cfg, crossview_preset=None)
    tr = replay(m, cfg, covariance=False)
    for i in (30, 60, 155, 319):
        batch = smooth(m.up_to(float(m.t_s[i])), cfg, marginals=False).poses[-1]
        assert np.hypot(*(tr.filter_poses[i, :2] - batch[:2])) < 0.02, i


def test_first_gps_fix_counts_at_once():
    """The first GPS fix counts at the update it arrives in, not one period later."""
    tr = Tracker(_cfg())
    tr.add_frame(100.0, initial=np.array([3.0, -2.0, 0.0]))  # a guess 3.6 m off
    tr.add_gps(100.0, np.array([0.0, 0.0]), 2.0)
    tr.update()
    assert np.hypot(*tr.estimate(0)[0][:2]) < 0.1


def _confident_failures(m, rows: slice, offset_m: float):
    """Cross-view rows replaced by failures that claim inlier-like certainty."""
    pose, cov = m.cv_pose.copy(), m.cv_cov.copy()
    k = np.arange(m.cv_frame.size)[rows]
    yaw = m.truth[m.cv_frame[k], 2]
    pose[k, 0] = m.truth[m.cv_frame[k], 0] - offset_m * np.sin(yaw)  # to the left
    pose[k, 1] = m.truth[m.cv_frame[k], 1] + offset_m * np.cos(yaw)
    cov[k] = np.diag([1.0, 1.0, 1e-3])
    return replace(m, cv_pose=pose, cv_cov=cov)


def test_gate_rejects_confident_failures_at_start_up():
    """The first 15 rows lock 20 m beside the road claiming 1 m: with the gate the start
    matches the same drive without those rows (its error there is this seed's GPS bias)."""
    clean = synthetic_measurements(200, seed=13)
    m = _confident_failures(clean, slice(0, 15), 20.0)
    keep = slice(15, None)  # the best a gate can do: as if those rows never came
    ideal = replace(
        clean,
        cv_frame=clean.cv_frame[keep],
        cv_pose=clean.cv_pose[keep],
        cv_cov=clean.cv_cov[keep],
        cv_score=clean.cv_score[keep],
    )

    def p95_start(meas, gate):
        tr = replay(meas, _cfg(gate=gate), covariance=False)
        return np.percentile(np.hypot(*(tr.filter_poses[:40, :2] - m.truth[:40, :2]).T), 95), tr

    ref, _ = p95_start(ideal, True)
    on, tr = p95_start(m, True)
    off, _ = p95_start(m, False)
    assert on <= ref + 1.0 and off >= ref + 5.0
    assert any("disagreeing with GPS" in ln for ln in tr.drops.lines())


def test_gate_keeps_inliers():
    m = synthetic_measurements(600, seed=14, crossview_preset="kitti_same_area")
    on = replay(m, _cfg(gate=True), covariance=False)
    off = replay(m, _cfg(gate=False), covariance=False)
    n_rej = sum(n for (src, _), n in on.drops.counts.items() if src == "crossview")
    big = np.hypot(*(m.cv_pose[:, :2] - m.truth[m.cv_frame, :2]).T) > 3.0
    assert n_rej <= big.sum() + 6  # essentially only failures go
    assert _median(on.filter_poses, m.truth) <= 1.05 * _median(off.filter_poses, m.truth)


def test_start_up_without_gps_needs_agreeing_rows():
    m = _confident_failures(synthetic_measurements(300, seed=15).without_gps(), slice(20, 26), 15.0)
    tr = replay(m, _cfg(gate=True), covariance=False)
    lines = " ".join(tr.drops.lines())
    assert "without a GPS fix" in lines  # the first seconds wait for GPS
    e = np.hypot(*(tr.filter_poses[:, :2] - m.truth[:, :2]).T)
    assert np.median(e[100:]) < 2.0


def test_partial_relinearization_check_keeps_the_answers_and_does_less_work():
    """``isam2.partial_relinearization_check`` (the default) looks for variables to
    relinearize only where an update touches the Bayes tree: the same filtering answers as
    the full scan, with fewer variables re-eliminated."""
    m = synthetic_measurements(400, seed=8, cfg=FusionConfig())
    runs = {}
    for partial in (True, False):
        cfg = _cfg(partial_relinearization_check=partial)
        tr = Tracker(cfg)
        feed_reelim = 0
        feed = MeasurementFeed(tr, m, float(m.cv_pose[0, 2]))
        poses = np.zeros((m.n_frames, 3))
        cv = {int(f): k for k, f in enumerate(m.cv_frame)}
        for i in range(m.n_frames):
            feed.frame(i)
            if i in cv:
                tr.add_crossview(m.t_s[i], m.cv_pose[cv[i]], m.cv_cov[cv[i]])
            tr.update()
            feed_reelim += int(tr.last_result.getVariablesReeliminated())
            poses[i] = tr.estimate(i)[0]
        runs[partial] = (poses, feed_reelim)
    d = np.hypot(*(runs[True][0][:, :2] - runs[False][0][:, :2]).T)
    assert np.median(d) < 0.01 and d.max() < 0.1
    assert runs[True][1] < 0.8 * runs[False][1]


def test_fixed_lag_outputs_are_the_batch_answer_of_the_data_up_to_then():
    """The lag-L output of frame j is frame j as smoothed from the data up to t_j + L; the
    last frames, which never become L old, take the end-of-drive estimate."""
    cfg = _cfg(gate=False, relinearize_threshold=1e-4)
    m = synthetic_measurements(320, seed=12, cfg=cfg, crossview_preset=None)
    tr = replay(m, cfg, output_lags_s=(1.0, 3.0))
    assert set(tr.lag_poses) == {1.0, 3.0}
    for lag in (1.0, 3.0):
        for j in (20, 100, 250):
            due = int(np.searchsorted(m.t_s, m.t_s[j] + lag - 1e-9))
            batch = smooth(m.up_to(float(m.t_s[due])), cfg, marginals=False).poses[j]
            assert np.hypot(*(tr.lag_poses[lag][j, :2] - batch[:2])) < 0.02, (lag, j)
        tail = m.t_s > m.t_s[-1] - lag + 1e-9
        assert np.allclose(tr.lag_poses[lag][tail], tr.final_poses[tail])
        assert np.all(np.linalg.eigvalsh(tr.lag_cov[lag][:, :2, :2]) > 0)
    # Smoothing later shrinks the uncertainty: lag 3 s is no wider than lag 1 s, which is
    # no wider than the filter (to 0.1 %: the GPS bias chain's newest term is replaced
    # when the next fix arrives, so the model of the data so far changes a little).
    tr2 = {k: np.trace(c[:, :2, :2], axis1=1, axis2=2) for k, c in tr.lag_cov.items()}
    f = np.trace(tr.filter_cov[:, :2, :2], axis1=1, axis2=2)
    assert np.all(tr2[3.0] <= 1.001 * tr2[1.0]) and np.all(tr2[1.0] <= 1.001 * f)
    assert np.median(tr2[3.0]) < 0.9 * np.median(f)


def test_output_lags_must_fit_the_fixed_lag_window():
    import pytest

    from sequences.errors import ConfigError

    with pytest.raises(ConfigError, match="does not fit in a fixed-lag window"):
        Tracker(_cfg(), fixed_lag_s=3.0, output_lags_s=(5.0,))
    # The preset's lags are kept as far as the window holds them.
    assert Tracker(_cfg(), fixed_lag_s=3.0).output_lags_s == (2.0,)


def test_no_crossview_heading_before_the_heading_is_established():
    """Rows whose heading is 136 deg off at the start of a drive (a patch cut at a wrong
    heading prior) are taken for their position only: the start keeps the heading that GPS
    and odometry establish, where taking them whole turns the young track."""
    cfg = _cfg(gate=True)
    m = synthetic_measurements(300, seed=21, cfg=cfg, crossview_preset="kitti_same_area")
    pose = m.cv_pose.copy()
    early = m.t_s[m.cv_frame] < m.t_s[0] + 3.0
    pose[early, 2] += np.radians(136.0)
    bad = replace(m, cv_pose=pose)
    tr = replay(bad, cfg, covariance=False)
    yaw_err = np.degrees(np.abs(wrap_angle(tr.filter_poses[:, 2] - m.truth[:, 2])))
    first10 = m.t_s < m.t_s[0] + 10.0
    assert any("position only" in ln for ln in tr.drops.lines())
    # Without the start-up rule: every row's heading trusted at once.
    d = cfg.model_dump()
    d["isam2"]["crossview_gate"]["heading_sigma_deg"] = 180.0
    naive = replay(bad, FusionConfig.model_validate(d, strict=False), covariance=False)
    naive_err = np.degrees(np.abs(wrap_angle(naive.filter_poses[:, 2] - m.truth[:, 2])))
    late = m.t_s > m.t_s[0] + 6.0
    assert np.median(yaw_err[first10 & late]) < 2.0
    assert np.max(naive_err[first10]) > 20.0 and np.max(naive_err[first10]) > 5 * np.max(
        yaw_err[first10 & late]
    )


def test_fixed_lag_forgets_frames_outside_the_window_and_answers_the_same(monkeypatch):
    """Under a fixed lag the tracker keeps only the frames of its window (memory stops
    growing on long drives); forgetting the rest changes no answer and no drop count."""
    cfg = _cfg()
    m = synthetic_measurements(600, seed=5, cfg=cfg)
    kept = []
    original = Tracker._forget_before_window

    def recording(self):
        original(self)
        kept.append((len(self.t_frames.kept), len(self.motions.kept), len(self._gps.kept)))

    monkeypatch.setattr(Tracker, "_forget_before_window", recording)
    a = replay(m, cfg, fixed_lag_s=3.0, output_lags_s=(1.0, 2.0), latency_frames=3)
    monkeypatch.setattr(Tracker, "_forget_before_window", lambda self: None)
    b = replay(m, cfg, fixed_lag_s=3.0, output_lags_s=(1.0, 2.0), latency_frames=3)
    for x, y in ((a.filter_poses, b.filter_poses), (a.final_poses, b.final_poses)):
        np.testing.assert_array_equal(x, y)
    for lag in (1.0, 2.0):
        np.testing.assert_array_equal(a.lag_poses[lag], b.lag_poses[lag])
        np.testing.assert_array_equal(a.lag_cov[lag], b.lag_cov[lag])
    assert a.drops.counts == b.drops.counts
    # 3 s at 10 Hz: the window's 31 frames, 2 before it, the frames of the due lag outputs.
    frames, motions, epochs = np.array(kept[100:]).T
    assert frames.max() <= 31 + 2 + 1 and motions.max() <= frames.max() and epochs.max() <= 3


@pytest.mark.parametrize("fixed_lag_s", [None, 10.0])
def test_young_track_with_precise_odometry_is_solvable(fixed_lag_s):
    """One fix on frame 0 (heading known to pi) and visual-odometry-like motion that knows
    the turn to 1e-4 rad: the Hessian is positive definite, but gtsam's Cholesky calls the
    clique indeterminate (its last two diagonal entries 2^12 apart); QR solves it, and
    ``auto`` eliminates by QR until the heading is known, then by Cholesky."""
    motion = np.array([0.67, 0.0, 0.003])
    cov = np.diag([0.02**2, 0.01**2, 2.5e-4**2])

    def run(factorization: str, frames: int = 2, fixes_every: int = 10) -> Tracker:
        tr = Tracker(_cfg(factorization=factorization), fixed_lag_s=fixed_lag_s)
        tr.add_frame(100.0, initial=np.array([1.2, 0.3, 0.0]))
        tr.add_gps(100.0, np.array([1.2, 0.3]), 2.0)
        tr.update()
        for i in range(1, frames):
            tr.add_frame(100.0 + 0.1 * i, motion, cov)
            if i % fixes_every == 0:  # GPS along the truth (the guess's heading, 0)
                tr.add_gps(100.0 + 0.1 * i, np.array([1.2 + 0.67 * i, 0.3]), 2.0)
            tr.update()
        return tr

    for factorization in ("qr", "auto"):
        tr = run(factorization)
        pose, P = tr.estimate(1, covariance=True)
        assert np.allclose(pose, [1.87, 0.3, 0.003], atol=1e-6)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        assert tr.factorization == "qr"
    with pytest.raises(SatfuseError, match="cannot solve the graph at frame 1"):
        run("cholesky")
    # Once GPS along the track has fixed the heading, auto goes on by Cholesky, to the
    # same answers as QR throughout.
    auto, qr = run("auto", frames=300), run("qr", frames=300)
    assert auto.factorization == "cholesky" and qr.factorization == "qr"
    assert np.nanmax(np.abs(auto.trajectory() - qr.trajectory())) < 1e-5
