"""Offline cross-view rows: the smoothed query heading of ``localize --prior-heading
smoothed``, and crossview_offline.csv taken by compare's offline methods only."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from fusion.commands import DriveInputs, compare_drive, offline_inputs
from fusion.compare import OFFLINE_METHODS
from fusion.frontend import gps_heading_prior
from fusion.inputs import OFFLINE_CROSSVIEW_CSV
from sequences.commands import write_sensor_sidecars
from sequences.frames import wrap_angle
from sequences.kitti_raw import open_drive
from sequences.sidecars import CrossviewRows, read_crossview_csv, write_crossview_csv
from tests.drive_fixtures import circle_poses, write_drive


@pytest.fixture(scope="module")
def drive_with_sidecars(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("offline")
    drive = write_drive(tmp, circle_poses(200, radius_m=60.0))
    side = tmp / "side"
    write_sensor_sidecars(drive, crossview="kitti_same_area", seed=3, out=side, log=lambda _l: None)
    return drive, side


def test_the_smoothed_heading_is_known_from_the_first_frame(drive_with_sidecars):
    drive, side = drive_with_sidecars
    d = open_drive(drive)
    truth = d.poses_enu(d.datum)
    causal, sig_causal, how_causal = gps_heading_prior(drive, side, d.datum)
    smoothed, sig_smoothed, how_smoothed = gps_heading_prior(drive, side, d.datum, "smoothed")
    assert "iSAM2" in how_causal and "smoother" in how_smoothed
    limit = np.radians(5.0)
    # The filter needs the first seconds of motion; the smoother has the whole drive.
    assert sig_causal[0] > limit and np.all(sig_smoothed < limit)
    assert np.abs(wrap_angle(smoothed[:, 2] - truth[:, 2])).max() < 3.0 * sig_smoothed.max()
    # The position is the GPS fix either way: the rows' errors do not follow the smoother.
    np.testing.assert_array_equal(causal[:, :2], smoothed[:, :2])
    with pytest.raises(ValueError, match="heading"):
        gps_heading_prior(drive, side, d.datum, "future")


def test_compare_gives_offline_rows_to_the_offline_methods_only(drive_with_sidecars, tmp_path):
    drive, side = drive_with_sidecars
    rows = read_crossview_csv(side / "crossview.csv")
    assert len(rows) == 200
    # Online rows: the first half of the drive missing, as when the heading is not yet known.
    online = tmp_path / "side"
    online.mkdir()
    for name in ("gps.csv", "odometry.csv"):
        (online / name).write_bytes((side / name).read_bytes())
    later = CrossviewRows(*(getattr(rows, f.name)[100:] for f in fields(CrossviewRows)))
    write_crossview_csv(online / "crossview.csv", later)
    inputs = DriveInputs(drive, config="default", sidecars=online)
    assert offline_inputs(inputs) is None
    compare_drive(inputs, tmp_path / "online", log=lambda _l: None, progress=False)
    write_crossview_csv(online / OFFLINE_CROSSVIEW_CSV, rows)
    assert offline_inputs(inputs).crossview == online / OFFLINE_CROSSVIEW_CSV
    # A file named on the command line wins over the folder's offline file.
    named = DriveInputs(drive, config="default", sidecars=online, crossview=side / "crossview.csv")
    assert offline_inputs(named) is None
    compare_drive(inputs, tmp_path / "both", log=lambda _l: None, progress=False)
    before = json.loads((tmp_path / "online" / "metrics.json").read_text())["methods"]
    after = json.loads((tmp_path / "both" / "metrics.json").read_text())["methods"]
    for name in ("fused_isam2", "ekf", "gps_odometry"):  # online: the same rows, the same answer
        assert after[name]["position_error_m"] == before[name]["position_error_m"]
    for name in OFFLINE_METHODS:  # offline: the first half has rows now
        assert after[name]["position_error_m"] != before[name]["position_error_m"]
    assert after["crossview"]["consistency"]["frames"] == 200
    assert before["crossview"]["consistency"]["frames"] == 100
    report = (tmp_path / "both" / "report.md").read_text()
    assert "100 for the online methods" in report and "200 for the offline ones" in report
