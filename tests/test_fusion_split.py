"""compare-split: a data set's split compared drive by drive, then pooled from the files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from fusion.split import (
    bootstrap_intervals,
    compare_split,
    pool_folders,
    read_drive_folder,
    split_drives,
)
from sequences.commands import write_sensor_sidecars
from sequences.errors import InputError
from tests.drive_fixtures import circle_poses, write_drive

DATE = "2011_10_03"


def _dataset(tmp_path, n_drives=3, frames=150):
    """DATASET/raw_data/DATE/<drive> with truth, DATASET/side/<drive> with simulated GPS,
    odometry and cross-view rows, and DATASET/test2.txt listing a few frames of each."""
    root = tmp_path / "ds"
    lines = []
    for k in range(n_drives):
        name = f"{DATE}_drive_{k + 1:04d}_sync"
        scratch = tmp_path / f"w{k}"
        drive = write_drive(scratch, circle_poses(frames, radius_m=40.0 + 10 * k))
        dest = root / "raw_data" / DATE / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(drive), dest)
        write_sensor_sidecars(
            dest,
            crossview="kitti_cross_area",
            seed=k + 1,
            out=root / "side" / name,
            log=lambda _l: None,
        )
        lines += [f"{DATE}/{name}/{i:010d}.png" for i in (0, 7, 30)]
    # Unsorted and repeated: the drives come back sorted, once each.
    (root / "test2.txt").write_text("\n".join(reversed(lines)) + "\n")
    return root


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("split")
    ds = _dataset(tmp)
    out = tmp / "out"
    pooled, _ = compare_split(
        ds, "test2", out, config="default", resamples=200, log=lambda _l: None, progress=False
    )
    return ds, out, pooled


def test_drives_of_a_split_are_sorted_with_their_sidecars(compared):
    ds, _, _ = compared
    drives = split_drives(ds, "test2")
    assert [d.name for d in drives] == [f"{DATE}_drive_{k:04d}_sync" for k in (1, 2, 3)]
    assert all((d.sidecars / "crossview.csv").is_file() for d in drives)


def test_the_pool_is_every_frame_of_every_drive(compared):
    ds, out, pooled = compared
    assert pooled["drives"] == 3 and pooled["frames"] == 450
    on_disk = json.loads((out / "pooled.json").read_text())
    assert on_disk["config"] == "default" and len(on_disk["config_sha256"]) == 64
    # The pooled median and share are those of the concatenated frames of the folders.
    errs, inside = [], []
    for d in split_drives(ds, "test2"):
        truth, methods = read_drive_folder(out / d.name)
        est, cov = methods["fused_batch"]
        e = np.hypot(*(est[:, :2] - truth[:, :2]).T)
        errs.append(e)
        dx = (truth[:, :2] - est[:, :2])[:, :, None]
        nees = (dx.transpose(0, 2, 1) @ np.linalg.inv(cov[:, :2, :2]) @ dx)[:, 0, 0]
        inside.append(nees <= -2.0 * np.log(0.05))
        # Each drive's own metrics.json agrees with what its files say.
        one = json.loads((out / d.name / "metrics.json").read_text())["methods"]["fused_batch"]
        assert one["position_error_m"]["median"] == pytest.approx(np.median(e), abs=1e-5)
    fb = pooled["methods"]["fused_batch"]
    assert fb["position_error_m"]["median"] == pytest.approx(
        np.median(np.concatenate(errs)), abs=1e-5
    )
    assert fb["coverage_95"] == pytest.approx(np.concatenate(inside).mean(), abs=1e-6)
    lo, hi = fb["interval_90"]["coverage_95"]
    assert lo <= hi and min(x.mean() for x in inside) - 1e-9 <= lo
    assert hi <= max(x.mean() for x in inside) + 1e-9
    assert [r["drive"] for r in pooled["per_drive"]] == [d.name for d in split_drives(ds, "test2")]
    # Without crossview_offline.csv the offline methods had the online rows.
    for r in pooled["per_drive"]:
        assert r["online_crossview_rows"] == r["crossview_rows"] > 0
    report = (out / "pooled.md").read_text()
    assert "fused_batch" in report and "90 % interval" in report
    assert (out / "calibration.png").is_file() and (out / "per_drive.png").is_file()


def test_a_rerun_skips_done_drives_and_refuses_another_preset(compared, tmp_path):
    ds, out, pooled = compared
    first = out / f"{DATE}_drive_0001_sync" / "metrics.json"
    stamp = first.stat().st_mtime_ns
    again, _ = compare_split(
        ds, "test2", out, config="default", resamples=200, log=lambda _l: None, progress=False
    )
    assert first.stat().st_mtime_ns == stamp
    assert again["methods"]["fused_batch"] == pooled["methods"]["fused_batch"]
    with pytest.raises(InputError, match="another config"):
        compare_split(ds, "test2", out, config="network", log=lambda _l: None, progress=False)


def test_bootstrap_over_drives_brackets_the_spread_of_drives():
    # Two drives, one always inside, one never: resampling drives spans 0..1 in share.
    drives = [(np.full(100, 0.5), np.ones(100, bool)), (np.full(100, 2.0), np.zeros(100, bool))]
    iv = bootstrap_intervals(drives, resamples=400, seed=1)
    assert iv["coverage_95"] == [0.0, 1.0]
    assert iv["median_m"][0] == pytest.approx(0.5) and iv["median_m"][1] == pytest.approx(2.0)
    assert bootstrap_intervals(drives, resamples=0, seed=1)["median_m"] is None


def test_bad_splits_are_one_line_errors(tmp_path):
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "val.txt").write_text("")
    with pytest.raises(InputError, match=r"no such split file \(the data set has: val\)"):
        split_drives(ds, "test2")
    with pytest.raises(InputError, match="lists no frames"):
        split_drives(ds, "val")
    (ds / "test2.txt").write_text(f"{DATE}/{DATE}_drive_0009_sync/0000000000.png\n")
    with pytest.raises(InputError, match="drive of split test2 is missing"):
        split_drives(ds, "test2")
    (ds / "raw_data" / DATE / f"{DATE}_drive_0009_sync").mkdir(parents=True)
    with pytest.raises(InputError, match="fusion-sidecars.sh"):
        split_drives(ds, "test2")
    (ds / "test2.txt").write_text("frame.png\n")
    with pytest.raises(InputError, match="DATE/DRIVE/FRAME"):
        split_drives(ds, "test2")


def test_a_folder_whose_times_are_not_the_truths_is_refused(compared, tmp_path):
    _, out, _ = compared
    folder = tmp_path / "d"
    shutil.copytree(out / f"{DATE}_drive_0001_sync", folder)
    tum = folder / "gps.tum"
    lines = tum.read_text().splitlines()
    head = [ln for ln in lines if ln.startswith("#")]
    body = [ln for ln in lines if not ln.startswith("#")]
    t, rest = body[0].split(" ", 1)
    body[0] = f"{float(t) + 0.05:.9f} {rest}"
    tum.write_text("\n".join(head + body) + "\n")
    with pytest.raises(InputError, match="not frames of ground_truth.tum"):
        pool_folders([folder])
