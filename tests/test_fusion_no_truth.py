"""Drives without ground truth: smooth, track and compare report what the sensors say."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fusion.config import load_fusion_config
from fusion.inputs import load_measurements
from fusion.selfcheck import gps_nis, method_selfcheck, odometry_scale
from sequences.frames import enu_to_geodetic
from sequences.sidecars import GpsFixes, OdometryRows, write_gps_csv, write_odometry_csv
from tests.drive_fixtures import DATUM, circle_poses, write_drive

SCALE = 1.03  # the odometry measures 3 % too far


def _truth_drive(tmp_path, n=200, sigma_m=1.5, seed=0):
    """A drive with truth, white GPS of ``sigma_m`` at every frame and odometry that reads
    ``SCALE`` times the true speed."""
    from sequences.kitti_raw import open_drive
    from sequences.sensors import ground_truth_motion

    poses = circle_poses(n)
    drive = write_drive(tmp_path, poses)
    t = open_drive(drive).t_s
    v, w = ground_truth_motion(t, poses)
    write_odometry_csv(drive / "odometry.csv", OdometryRows(t, SCALE * v, w))
    rng = np.random.default_rng(seed)
    xy = poses[:, :2] + rng.normal(0.0, sigma_m, (n, 2))
    lla = enu_to_geodetic(xy[:, 0], xy[:, 1], np.zeros(n), DATUM)
    write_gps_csv(
        drive / "gps.csv", GpsFixes(t, lla[:, 0], lla[:, 1], lla[:, 2], np.full(n, sigma_m))
    )
    return drive, poses


def test_gps_nis_and_odometry_scale_of_the_truth(tmp_path):
    drive, _ = _truth_drive(tmp_path, n=400)
    cfg = load_fusion_config("default")
    m = load_measurements(drive, cfg, use_crossview=False)
    zero = np.zeros((m.n_frames, 3, 3))
    d2 = gps_nis(m, m.truth, zero)
    assert d2.size == m.n_frames
    # White fixes of the stated sigma about the truth: chi-square, 2 dof.
    assert np.mean(d2 <= 5.991) == pytest.approx(0.95, abs=0.03)
    assert np.mean(d2) == pytest.approx(2.0, abs=0.3)
    # A claimed position covariance three times the fixes' own shrinks them by four.
    wide = np.zeros((m.n_frames, 3, 3))
    wide[:, 0, 0] = wide[:, 1, 1] = 3 * 1.5**2
    np.testing.assert_allclose(gps_nis(m, m.truth, wide), d2 / 4.0)
    # The truth's distance over the odometry's: 1 / SCALE.
    assert odometry_scale(m, m.truth, cfg) == pytest.approx(1.0 / SCALE, abs=2e-3)
    entry = method_selfcheck("truth", m, m.truth, wide, cfg)
    assert entry["gps_residual_m"]["fixes"] == m.n_frames
    assert entry["gps_residual_m"]["median"] == pytest.approx(
        1.5 * np.sqrt(2 * np.log(2)), rel=0.15
    )
    assert entry["ellipse95_major_m"]["median"] == pytest.approx(
        np.sqrt(-2 * np.log(0.05) * 3 * 1.5**2), rel=1e-6
    )
    # The GPS method is the fixes: no residuals of its own.
    assert method_selfcheck("gps", m, m.truth, wide, cfg)["gps_residual_m"] is None


@pytest.fixture(scope="module")
def bag_drive(tmp_path_factory):
    """A drive with truth, simulated RTK GPS and wheel odometry, written to a ROS bag and
    imported: a drive with GPS and odometry and no ground truth. Returns (imported drive,
    scratch folder, the odometry's simulated distance scale)."""
    from sequences.commands import write_sensor_sidecars
    from sequences.kitti_raw import open_drive
    from sequences.rosbag_import import import_bag
    from sequences.sensors import load_odometry_preset, simulate_odometry
    from sequences.sidecars import read_gps_csv, read_odometry_csv
    from tests.bag_fixtures import sidecar_bag

    tmp = tmp_path_factory.mktemp("no_truth")
    poses = circle_poses(220)
    truth_drive = write_drive(tmp / "truth", poses)
    side = write_sensor_sidecars(
        truth_drive, gps="rtk", out=tmp / "side", seed=4, log=lambda _: None
    )
    t = open_drive(truth_drive).t_s
    scale = simulate_odometry(t, poses, load_odometry_preset("wheel"), 4).speed_scale
    gps, odo = read_gps_csv(side / "gps.csv"), read_odometry_csv(side / "odometry.csv")
    import_bag(sidecar_bag(tmp / "drive.bag", "rosbag1", gps, odo), tmp / "imported")
    return tmp / "imported", tmp, scale


@pytest.mark.slow
def test_compare_smooth_track_without_truth(bag_drive):
    from fusion.cli import main

    drive, tmp, sim_scale = bag_drive
    assert not (drive / "oxts").exists()
    out = tmp / "compare"
    assert main(["compare", "--drive", str(drive), "--out", str(out)]) == 0
    assert not (out / "metrics.json").exists()
    sc = json.loads((out / "selfcheck.json").read_text())
    assert sc["ground_truth"] is False and "need" in sc["errors"]
    assert {"gps", "gps_odometry", "fused_batch", "fused_isam2", "ekf", "ekf_rts"} <= set(
        sc["methods"]
    )
    fb = sc["methods"]["fused_batch"]
    assert fb["frames"] == sc["frames"] and fb["gps_residual_m"]["fixes"] == sc["gps_fixes"] > 100
    # RTK fixes (3 cm) against a smoothed track: residuals of centimetres.
    assert 0.003 < fb["gps_residual_m"]["median"] < 0.1
    assert 0.0 <= fb["gps_nis"]["inside_95"] <= 1.0 and fb["gps_nis"]["mean"] > 0
    # The odometry reads sim_scale times the true distance: the track finds its inverse.
    assert abs(sim_scale - 1.0) > 0.01
    assert fb["odometry_scale"] == pytest.approx(1.0 / sim_scale, abs=0.005)
    assert fb["ellipse95_major_m"]["median"] > 0
    for name in sc["methods"]:
        assert (out / f"{name}.tum").stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "without ground truth" in report and "no ground truth" in report
    assert "| fused_batch |" in report and "median m" not in report
    assert (out / "trajectories.png").stat().st_size > 1000
    assert (out / "gps_residuals.png").stat().st_size > 1000

    assert main(["smooth", "--drive", str(drive), "--out", str(tmp / "s")]) == 0
    s = json.loads((tmp / "s" / "selfcheck.json").read_text())
    assert set(s["methods"]) == {"fused_batch"}
    assert s["methods"]["fused_batch"]["gps_residual_m"] == pytest.approx(
        fb["gps_residual_m"], rel=1e-3
    )
    assert main(["track", "--drive", str(drive), "--out", str(tmp / "t")]) == 0
    t = json.loads((tmp / "t" / "selfcheck.json").read_text())
    assert {"fused_isam2", "fused_isam2_final"} <= set(t["methods"])
    assert not (tmp / "t" / "metrics.json").exists()


def test_drive_without_gps_or_truth_is_one_line(tmp_path, capsys):
    """The real Jackal bag's kind: odometry only, so no datum and nothing anchors it."""
    from fusion.cli import main
    from sequences.rosbag_import import import_bag
    from sequences.rosbag_synth import NS, ODOM_T, Msgs, write_bag
    from tests.bag_fixtures import T0_NS

    m = Msgs("rosbag1")
    msgs = [
        ("/odom", ODOM_T, t, m.odometry(t, 1.0, 0.1)) for t in T0_NS + np.arange(100) * NS // 50
    ]
    import_bag(write_bag(tmp_path / "odo.bag", "rosbag1", msgs), tmp_path / "drive")
    assert main(["smooth", "--drive", str(tmp_path / "drive"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no ground truth and no GPS" in err[0]
