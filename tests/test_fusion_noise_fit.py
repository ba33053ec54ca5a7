"""``satfuse fit-noise``: noise models fitted from drives with known simulated noise.

The drives carry ground truth, a cross-view front end with per-axis AR(1) errors, claimed
covariances a known factor too wide and i.i.d. gross failures, GPS with white noise plus a
Gauss-Markov bias (sequences.sensors.simulate_gps) and wheel odometry with a scale error
and a gyro bias (simulate_odometry), so each fitted number has a known answer.
"""

from __future__ import annotations

import math
import shlex
import shutil
import sys

import numpy as np
import pytest

from fusion.config import AxisScale, AxisSeconds, FusionConfig, load_fusion_config
from fusion.noise_fit import (
    DriveSource,
    check_provenance,
    file_sha256,
    fit_noise,
    write_preset,
)
from fusion.synthetic import random_drive
from sequences.errors import InputError
from sequences.frames import rot2, wrap_angle
from sequences.kitti_raw import open_drive
from sequences.sensors import GpsPreset, OdometryPreset, simulate_gps, simulate_odometry
from sequences.sidecars import (
    GpsFixes,
    crossview_rows_from_enu,
    read_crossview_csv,
    write_crossview_csv,
    write_gps_csv,
    write_odometry_csv,
)
from tests.drive_fixtures import DATUM, write_drive

# The simulated front end, per axis (longitudinal, lateral, yaw).
CV_TAU_S = np.array([0.8, 0.3, 0.5])
CV_SIGMA = np.array([2.0, 0.6, math.radians(1.0)])
CV_CLAIM = np.array([1.5, 2.0, 1.2])  # claimed sigma / true sigma: core scale 1 / CLAIM^2
CV_FAILURE = 0.1
GPS = GpsPreset(
    name="test",
    rate_hz=2.0,
    white_sigma_m=1.0,
    bias_sigma_m=2.0,
    bias_tau_s=6.0,
    reported_sigma_h_m=2.5,
    dropouts={"rate_per_hour": 20.0, "duration_s": [2.0, 6.0]},
)
ODO = OdometryPreset(
    name="test",
    speed_scale_sigma=0.02,
    speed_noise_mps=0.05,
    yaw_rate_bias_sigma_radps=0.003,
    yaw_rate_noise_radps=0.005,
)
FRAMES = 3000  # 300 s at 10 Hz per drive
SEEDS = (0, 1, 2)
DATE = "2026-01-01T00:00:00Z"


def crossview_sim(t_s, truth, seed, every_frame=False):
    """Rows with per-axis AR(1) errors in the true vehicle frame, 10 % gross failures
    claiming an inlier's covariance, and 10 % of the frames without a row. Returns the rows
    and, per row, whether it is a failure and its true error (m)."""
    rng = np.random.default_rng(seed)
    n = t_s.size
    rho = np.exp(-np.diff(t_s, prepend=t_s[0] - 1e9)[:, None] / CV_TAU_S[None, :])
    w = rng.normal(size=(n, 3))
    g = np.empty((n, 3))
    g[0] = w[0]
    for k in range(1, n):
        g[k] = rho[k] * g[k - 1] + np.sqrt(1 - rho[k] ** 2) * w[k]
    e = g * CV_SIGMA
    fail = rng.random(n) < CV_FAILURE
    nf = int(fail.sum())
    # Gross failures: 15-40 m off in any direction (a match elsewhere in the search range),
    # up to 90 deg in yaw.
    r_m, ang = rng.uniform(15, 40, nf), rng.uniform(-np.pi, np.pi, nf)
    e[fail] = np.column_stack(
        [r_m * np.cos(ang), r_m * np.sin(ang), np.radians(rng.uniform(-90, 90, nf))]
    )
    keep = np.ones(n, bool) if every_frame else rng.random(n) > 0.1
    d = np.einsum("nij,nj->ni", rot2(truth[:, 2]), e[:, :2])
    est = np.column_stack([truth[:, :2] + d, wrap_angle(truth[:, 2] + e[:, 2])])
    R = np.zeros((n, 3, 3))
    R[:, :2, :2] = rot2(truth[:, 2])
    R[:, 2, 2] = 1.0
    cov = R @ np.diag((CV_CLAIM * CV_SIGMA) ** 2) @ np.swapaxes(R, 1, 2)
    rows = crossview_rows_from_enu(t_s[keep], est[keep], cov[keep], np.full(keep.sum(), 0.8), DATUM)
    return rows, fail[keep], np.hypot(e[keep, 0], e[keep, 1])


def make_drive(root, n, seed, gps=GPS, gps_sigma=True):
    """A drive with ground truth and its three sidecars; returns (path, odometry simulation,
    failure flags, error sizes of the cross-view rows)."""
    _, poses = random_drive(n, seed)
    path = write_drive(root / f"drive{seed}", poses)
    d = open_drive(path)
    t, truth = d.t_s, d.poses_enu()
    rows, fail, size = crossview_sim(t, truth, seed)
    write_crossview_csv(path / "crossview.csv", rows)
    fixes = simulate_gps(t, np.column_stack([truth[:, :2], np.zeros(n)]), DATUM, gps, seed).fixes
    if not gps_sigma:
        fixes = GpsFixes(
            fixes.t_s, fixes.lat_deg, fixes.lon_deg, fixes.alt_m, np.full(len(fixes), np.nan)
        )
    write_gps_csv(path / "gps.csv", fixes)
    odo = simulate_odometry(t, truth, ODO, seed)
    write_odometry_csv(path / "odometry.csv", odo.rows)
    return path, odo, fail, size


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    root = tmp_path_factory.mktemp("fit")
    return [make_drive(root, FRAMES, s) for s in SEEDS]


@pytest.fixture(scope="module")
def fitted(drives):
    return fit_noise(
        [d[0] for d in drives],
        load_fusion_config("default"),
        name="fitted",
        base_name="default",
        command="satfuse fit-noise (test)",
        date_utc=DATE,
    )


def test_fit_recovers_the_simulated_noise(drives, fitted):
    cfg, fig = fitted
    cv = cfg.crossview
    assert isinstance(cv.cov_scale, AxisScale) and isinstance(cv.error_correlation_s, AxisSeconds)
    # Variance scale per axis over the rows that are not gross failures: 1 / CLAIM^2
    # (estimator spread about 10 % on this data).
    np.testing.assert_allclose(cv.cov_scale_body(), 1.0 / CV_CLAIM**2, rtol=0.15)
    # Every row scores the same: the score says nothing, and the fit gives it no power.
    assert np.all(cv.score_power_body() == 0.0)
    # The drives' residual variance factors under the fitted preset: their median is the
    # reference, and drives made alike read alike (a ratio near 1 on each).
    ad = fig["crossview"]["adapt"]
    assert cv.adapt.enabled and len(ad["per_drive"]) == len(drives)
    ref = cv.adapt.reference_body()
    assert np.all((ref > 0.5) & (ref < 1.5))
    for row in ad["per_drive"]:
        f = np.array([row["residual_factors"][a] for a in ("longitudinal", "lateral", "yaw")])
        assert np.all((f / ref > 0.75) & (f / ref < 1.33))
    # Correlation time per axis: the AR(1) time constants (spread about 10 %).
    np.testing.assert_allclose(cv.correlation_s_body(), CV_TAU_S, rtol=0.15)
    # Whitened distances of a Gaussian core: 95 % quantile of chi with 3 dof, 2.80.
    assert 2.65 <= cv.kernel_threshold <= 2.95
    fails = np.concatenate([d[2] for d in drives])
    sizes = np.concatenate([d[3] for d in drives])
    gross = fig["crossview"]["gross_failures"]
    assert gross["share"] == pytest.approx(fails.mean(), abs=0.015)
    assert gross["median_m"] == pytest.approx(np.median(sizes[fails]), rel=0.15)

    # GPS: 1 m white, 2 m bias, tau 6 s; the total is sqrt(5) m against a reported 2.5 m.
    g, gf = cfg.gps, fig["gps"]
    assert gf["tau_s"]["source"] == "fitted"
    assert gf["white_sigma_m"]["value"] == pytest.approx(1.0, rel=0.25)
    assert g.bias.sigma_m == pytest.approx(2.0, rel=0.2)
    assert g.bias.tau_s == pytest.approx(6.0, rel=0.4)
    assert gf["total_sigma_m"]["value"] == pytest.approx(math.sqrt(5.0), rel=0.15)
    assert g.sigma_scale * 2.5 == pytest.approx(gf["total_sigma_m"]["value"], rel=1e-3)
    assert g.default_sigma_m == 2.5
    # The graph's split of the written figures gives back the fitted white and bias sigmas.
    from fusion.factors import FactorFactory
    from fusion.inputs import load_measurements

    m = load_measurements(drives[0][0], cfg)
    s_w, s_b = FactorFactory(cfg).split_sigma(m.gps_sigma_m)
    np.testing.assert_allclose(s_b, g.bias.sigma_m)
    np.testing.assert_allclose(s_w, gf["white_sigma_m"]["value"], rtol=2e-3)

    # Odometry: the model's sigma over the longest window against what the simulator's
    # drawn scale errors and gyro biases make of it (persistent errors, so they dominate).
    o, of = cfg.odometry, fig["odometry"]
    long_w = of["windows"][-1]
    assert long_w["frames"] == 50
    scale_err = np.array([d[1].speed_scale - 1.0 for d in drives])
    gyro_bias = np.array([d[1].yaw_rate_bias_radps for d in drives])
    dist_50 = 50 * 10.0 * 0.1  # random_drive: about 10 m/s at 10 Hz
    expect_long = np.sqrt(np.mean(scale_err**2)) * dist_50
    expect_yaw = np.sqrt(np.mean(gyro_bias**2)) * 50 * 0.1
    assert 0.67 < long_w["model_sigma"]["longitudinal"] / expect_long < 1.5
    assert 0.67 < long_w["model_sigma"]["yaw"] / expect_yaw < 1.5
    # ... and the unweighted least squares makes it right at that horizon, wider below.
    for axis in ("longitudinal", "yaw"):
        assert long_w["model_sigma"][axis] == pytest.approx(long_w["observed_sigma"][axis], rel=0.2)
        first = of["windows"][0]
        assert first["model_sigma"][axis] > first["observed_sigma"][axis]
    assert all(v >= 0 for v in (*o.sigma_long_m, *o.sigma_lat_m, *o.sigma_yaw_rad))
    # The default base calibrates the scale: the calibrated motions' sigma is fitted too, on
    # the motions as the batch's calibration leaves them, and right at the longest horizon.
    base = load_fusion_config("default")
    cal, cf = o.scale_calibration, of["scale_calibration"]
    assert cal.sigma_long_m != base.odometry.scale_calibration.sigma_long_m
    assert all(v >= 0 for v in cal.sigma_long_m)
    assert len(cf["median_scale_per_drive"]) == len(drives)
    # The calibration finds each drive's drawn scale error (the scale undoes speed_scale).
    drawn = np.array([d[1].speed_scale for d in drives])
    left = np.array(cf["median_scale_per_drive"]) * drawn - 1.0
    assert np.sqrt(np.mean(left**2)) < 0.5 * np.sqrt(np.mean((drawn - 1.0) ** 2))
    cal_long = cf["windows"][-1]
    assert cal_long["frames"] == 50
    assert cal_long["model_sigma_m"] == pytest.approx(cal_long["observed_sigma_m"], rel=0.2)
    assert cal_long["observed_sigma_m"] < long_w["observed_sigma"]["longitudinal"]
    assert cal.model_dump(exclude={"sigma_long_m"}) == base.odometry.scale_calibration.model_dump(
        exclude={"sigma_long_m"}
    )
    # Everything the fit does not touch is the base's.
    assert cfg.solver == base.solver and cfg.isam2 == base.isam2
    assert cfg.crossview.kernel == base.crossview.kernel and cfg.gps.kernel == base.gps.kernel


def test_written_preset_loads_back_equal_with_provenance(fitted, tmp_path):
    cfg, fig = fitted
    out = tmp_path / "fitted.yaml"
    write_preset(out, cfg, ["A test preset."])
    assert load_fusion_config(str(out)) == cfg
    text = out.read_text()
    head = text.splitlines()[:4]
    assert head[0] == "# A test preset." and head[1] == "# Made by: satfuse fit-noise (test)"
    assert any("Do not edit by hand: re-run the command" in line for line in text.splitlines()[:5])
    assert "cov_scale: {longitudinal: " in text and "sigma_long_m: [" in text
    order = [
        text.index(f"\n{key}:")
        for key in ("crossview", "gps", "odometry", "solver", "isam2", "provenance")
    ]
    assert order == sorted(order)
    p = load_fusion_config(str(out)).provenance
    assert p.base == "default" and p.date_utc == DATE and p.checkpoint is None
    assert len(p.drives) == len(SEEDS) and p.figures == fig
    assert p.figures["crossview"]["kernel_threshold"]["rule"]


def test_refitting_gives_the_same_numbers(drives, fitted):
    again = fit_noise(
        [d[0] for d in drives],
        load_fusion_config("default"),
        name="fitted",
        base_name="default",
        command="satfuse fit-noise (test)",
        date_utc=DATE,
    )
    assert again[0] == fitted[0] and again[1] == fitted[1]


def test_short_drive_keeps_the_base_tau_and_reports_why(tmp_path):
    # 40 s of GPS whose bias wanders over 10 minutes: its time constant cannot be measured.
    slow = GPS.model_copy(
        update={
            "bias_tau_s": 600.0,
            "dropouts": GPS.dropouts.model_copy(update={"rate_per_hour": 0.0}),
        }
    )
    path, *_ = make_drive(tmp_path, 400, 7, gps=slow, gps_sigma=False)
    cfg, fig = fit_noise([path], FusionConfig(), date_utc=DATE)
    tau = fig["gps"]["tau_s"]
    assert cfg.gps.bias.tau_s == FusionConfig().gps.bias.tau_s
    assert tau["value"] == cfg.gps.bias.tau_s and tau["source"].startswith("base: ")
    assert "longest 4" in tau["source"]  # "... (longest 40 s)"
    # No sigma_h in gps.csv: the total goes into default_sigma_m.
    assert cfg.gps.sigma_scale == 1.0
    assert cfg.gps.default_sigma_m == pytest.approx(fig["gps"]["total_sigma_m"]["value"], 1e-3)


def test_cli_writes_the_preset_and_warns_about_presets(drives, tmp_path, capsys, monkeypatch):
    from fusion.cli import main

    ckpt = tmp_path / "front.pt"
    ckpt.write_bytes(b"weights")
    out = tmp_path / "presets" / "net.yaml"
    argv = [
        "fit-noise",
        "--drive",
        *[str(d[0]) for d in drives[:2]],
        "--base",
        "network",
        "--checkpoint",
        str(ckpt),
        "--out",
        str(out),
    ]
    monkeypatch.setattr(sys, "argv", ["/usr/bin/satfuse", *argv])
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "cov_scale" in printed and "kernel_threshold" in printed and str(out) in printed
    cfg = load_fusion_config(str(out))
    p = cfg.provenance
    assert cfg.name == "net" and p.base == "network"
    assert p.command == shlex.join(["satfuse", *argv])
    assert p.checkpoint == str(ckpt) and p.checkpoint_sha256 == file_sha256(ckpt)
    assert p.satfuse_version and p.date_utc.endswith("Z")
    # Kept from the base: the network preset's solver and iSAM2 settings.
    net = load_fusion_config("network")
    assert cfg.isam2 == net.isam2 and cfg.crossview.error_model == net.crossview.error_model

    # smooth with a hand-set preset warns (after its output); with the fitted one it does not.
    small, *_ = make_drive(tmp_path / "small", 120, 9)
    assert main(["smooth", "--drive", str(small), "--out", str(tmp_path / "s1")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "warning: fusion preset 'default' is not fitted from data: its noise "
        "figures are hand-set (`satfuse fit-noise` fits them)"
    ]
    assert (
        main(["smooth", "--drive", str(small), "--config", str(out), "--out", str(tmp_path / "s2")])
        == 0
    )
    assert capsys.readouterr().err.strip() == ""


def _no_truth(path):
    """The drive without its oxts/: frames from image_02, the datum from gps.csv."""
    import cv2

    n = len(list((path / "oxts" / "data").iterdir()))
    (path / "image_02" / "data").mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(
            str(path / "image_02" / "data" / f"{i:010d}.png"), np.zeros((4, 4, 3), np.uint8)
        )
    shutil.copyfile(path / "oxts" / "timestamps.txt", path / "image_02" / "timestamps.txt")
    shutil.rmtree(path / "oxts")


def _few_rows(path):
    rows = read_crossview_csv(path / "crossview.csv")
    keep = np.zeros(len(rows), bool)
    keep[:40] = True
    write_crossview_csv(
        path / "crossview.csv",
        type(rows)(
            *(
                np.asarray(a)[keep]
                for a in (
                    rows.t_s,
                    rows.lat_deg,
                    rows.lon_deg,
                    rows.yaw_rad,
                    rows.cov_enyaw,
                    rows.score,
                )
            )
        ),
    )


def _not_pd(path):
    rows = read_crossview_csv(path / "crossview.csv")
    cov = rows.cov_enyaw.copy()
    cov[[5, 9]] = np.diag([1.0, -1.0, 0.01])
    write_crossview_csv(
        path / "crossview.csv",
        type(rows)(rows.t_s, rows.lat_deg, rows.lon_deg, rows.yaw_rad, cov, rows.score),
    )


def _no_rows(path):
    (path / "crossview.csv").unlink()


@pytest.mark.parametrize(
    "spoil, message",
    [
        (_no_truth, "the drive has no ground truth"),
        (_few_rows, "cross-view rows that are not gross failures"),
        (_not_pd, "2 cross-view rows have a covariance that is not positive definite"),
        (_no_rows, "no cross-view rows"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, spoil, message):
    from fusion.cli import main

    good, *_ = make_drive(tmp_path / "good", 300, 4)
    bad, *_ = make_drive(tmp_path / "bad", 300, 5)
    spoil(bad)
    out = tmp_path / "out.yaml"
    # Too few rows is judged over all the drives (a short drive still adds its pairs).
    drives = [str(bad)] if spoil is _few_rows else [str(good), str(bad)]
    assert main(["fit-noise", "--drive", *drives, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and str(bad) in err[0], err
    assert not out.exists()
    with pytest.raises(InputError, match=message):
        fit_noise([DriveSource(bad)], FusionConfig())


def test_check_provenance(fitted, tmp_path):
    cfg, _ = fitted
    warn = check_provenance(FusionConfig(), "default", None)
    assert "'default' is not fitted from data: its noise figures are hand-set" in warn
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    a.write_bytes(b"network a")
    b.write_bytes(b"network b")
    prov = cfg.provenance.model_copy(
        update={"checkpoint": str(a), "checkpoint_sha256": file_sha256(a)}
    )
    with_ckpt = cfg.model_copy(update={"provenance": prov})
    assert check_provenance(with_ckpt, "net", a) is None
    assert check_provenance(with_ckpt, "net", None) is None
    warn = check_provenance(with_ckpt, "net", b)
    assert str(a) in warn and str(b) in warn
    assert file_sha256(a)[:12] in warn and file_sha256(b)[:12] in warn
    # Fitted without a checkpoint: any checkpoint differs.
    assert "no recorded checkpoint" in check_provenance(cfg, "fitted", b)
    # The cache follows the file: a rewritten checkpoint is hashed again.
    before = file_sha256(b)
    b.write_bytes(b"network b, retrained")
    assert file_sha256(b) != before and check_provenance(with_ckpt, "net", b) is not None


def _two_part_errors(seed: int, s: float, tau_w: float, sigma_b: float, tau_b: float):
    """Errors of one axis on 6 stretches of 12 s at 10 Hz: a claim-scaled AR(1) part plus a
    Gauss-Markov offset that the claims know nothing of."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([100.0 * k + 0.1 * np.arange(120) for k in range(6)])
    owner = np.repeat(np.arange(6), 120)
    claim = np.exp(rng.uniform(np.log(0.5), np.log(8.0), t.size))  # claimed variances
    w, b = np.empty(t.size), np.empty(t.size)
    for k in range(t.size):
        if k == 0 or owner[k] != owner[k - 1]:
            w[k], b[k] = rng.normal(), sigma_b * rng.normal()
            continue
        pw, pb = np.exp(-0.1 / tau_w), np.exp(-0.1 / tau_b)
        w[k] = pw * w[k - 1] + np.sqrt(1 - pw**2) * rng.normal()
        b[k] = pb * b[k - 1] + sigma_b * np.sqrt(1 - pb**2) * rng.normal()
    return t, owner, claim, np.sqrt(s * claim) * w + b


@pytest.mark.slow
def test_offset_fit_recovers_both_parts():
    """The two-part fit (fit-noise with the cross-view offset) gives back the claim scale,
    the claim part's correlation time and the offset's sigma and time; on errors without
    an offset it finds none worth the name."""
    from fusion.noise_fit.crossview_bias import fit_offset

    t, owner, claim, e = _two_part_errors(0, 0.2, 0.8, 1.0, 3.0)
    update, fig = fit_offset(
        np.column_stack([e, e, e]), np.column_stack([claim] * 3), np.full(3, 1e-6), t, owner
    )
    b = update["bias"]
    assert b["enabled"] is True
    assert update["cov_scale"]["longitudinal"] == pytest.approx(0.2, rel=0.3)
    assert update["error_correlation_s"]["longitudinal"] == pytest.approx(0.8, rel=0.3)
    assert b["sigma_long_m"] == pytest.approx(1.0, rel=0.3)
    assert b["tau_s"]["longitudinal"] == pytest.approx(3.0, rel=0.5)
    nll, nll0 = fig["neg_log_likelihood"], fig["neg_log_likelihood_without_offset"]
    assert nll0["longitudinal"] - nll["longitudinal"] > 50  # the offset explains a lot

    t, owner, claim, e = _two_part_errors(1, 0.2, 0.8, 0.0, 3.0)
    update, fig = fit_offset(
        np.column_stack([e, e, e]), np.column_stack([claim] * 3), np.full(3, 1e-6), t, owner
    )
    nll, nll0 = fig["neg_log_likelihood"], fig["neg_log_likelihood_without_offset"]
    assert nll0["lateral"] - nll["lateral"] < 3.0
    assert update["cov_scale"]["lateral"] == pytest.approx(0.2, rel=0.3)
