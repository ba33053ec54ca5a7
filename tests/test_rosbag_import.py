"""ROS bags as drives: bags written with rosbags' own writers, read back exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sequences.errors import InputError
from sequences.kitti_raw import read_calib_cam_to_cam, read_timestamps
from sequences.rosbag_import import NOMINAL_CLOCK_OFFSET_NS, import_bag, list_bag
from sequences.rosbag_synth import (
    COMPRESSED_T,
    GPS_T,
    IMAGE_T,
    IMU_T,
    INFO_T,
    NS,
    ODOM_T,
    STORAGES,
    TWIST_T,
    Msgs,
    write_bag,
)
from sequences.sidecars import read_gps_csv, read_odometry_csv
from tests.bag_fixtures import T0_NS, bag_path

LAT0, LON0, ALT0 = 48.1351253, 11.5819806, 519.25


def gps_odom_messages(storage: str, n_gps: int = 20, odo_per_gps: int = 5):
    """GPS at 10 Hz (fix 3 without a fix, fix 5 with an unknown covariance) and odometry
    at 50 Hz, in log-time order."""
    m = Msgs(storage)
    msgs, fixes, odos = [], [], []
    for k in range(n_gps):
        t = T0_NS + k * NS // 10
        lat, lon, alt = LAT0 + 1e-5 * k, LON0 - 2e-5 * k, ALT0 + 0.1 * k
        status = -1 if k == 3 else 0
        cov_type = 0 if k == 5 else 2
        var_e, var_n = 1.0 + 0.1 * k, 2.0 + 0.1 * k
        msgs.append(
            ("/fix", GPS_T, t, m.navsatfix(t, lat, lon, alt, status, var_e, var_n, cov_type))
        )
        fixes.append((t, lat, lon, alt, status, cov_type, var_e, var_n))
        for j in range(odo_per_gps):
            to = t + j * NS // 50 + 1000
            v, w = 5.0 + 0.01 * (k * odo_per_gps + j), 0.02 * np.sin(0.1 * k + j)
            msgs.append(("/odom", ODOM_T, to, m.odometry(to, v, w)))
            odos.append((to, v, w))
    return msgs, fixes, odos


@pytest.mark.parametrize("storage", STORAGES)
def test_gps_and_odometry_read_back_exactly(tmp_path, storage):
    msgs, fixes, odos = gps_odom_messages(storage)
    bag = write_bag(bag_path(tmp_path, storage), storage, msgs)
    s = import_bag(bag, tmp_path / "drive")
    assert s.topics == {"gps": "/fix", "odometry": "/odom"}
    assert s.left_out["gps: fixes without a fix (status < 0)"] == 1
    assert s.left_out["gps: fixes with an unknown or unusable covariance (sigma_h empty)"] == 1

    g = read_gps_csv(tmp_path / "drive" / "gps.csv")
    kept = [f for f in fixes if f[4] >= 0]
    assert len(g) == len(kept) == len(fixes) - 1
    np.testing.assert_allclose(g.t_s, [f[0] / NS for f in kept], rtol=0, atol=1e-6)
    np.testing.assert_allclose(g.lat_deg, [f[1] for f in kept], rtol=0, atol=1e-10)
    np.testing.assert_allclose(g.lon_deg, [f[2] for f in kept], rtol=0, atol=1e-10)
    np.testing.assert_allclose(g.alt_m, [f[3] for f in kept], rtol=0, atol=1e-4)
    sigma = [np.sqrt((f[6] + f[7]) / 2) if f[5] else np.nan for f in kept]
    np.testing.assert_allclose(g.sigma_h_m, sigma, rtol=0, atol=1e-4)
    assert np.isnan(g.sigma_h_m[4])  # message 5, the fourth kept after the no-fix one

    o = read_odometry_csv(tmp_path / "drive" / "odometry.csv")
    np.testing.assert_allclose(o.t_s, [r[0] / NS for r in odos], rtol=0, atol=1e-6)
    np.testing.assert_allclose(o.speed_mps, [r[1] for r in odos], rtol=0, atol=5e-7)
    np.testing.assert_allclose(o.yaw_rate_radps, [r[2] for r in odos], rtol=0, atol=5e-9)

    # Every stream's stamps to the nanosecond; frames at 10 Hz over the odometry's span.
    d = tmp_path / "drive"
    np.testing.assert_array_equal(
        read_timestamps(d / "streams/gps/timestamps.txt"), [f[0] for f in fixes]
    )
    np.testing.assert_array_equal(
        read_timestamps(d / "streams/odometry/timestamps.txt"), [r[0] for r in odos]
    )
    frames = read_timestamps(d / "frames/timestamps.txt")
    assert frames[0] == odos[0][0] and np.all(np.diff(frames) == NS // 10)
    assert frames[-1] <= odos[-1][0] < frames[-1] + NS // 10
    assert s.datum == (LAT0, LON0, ALT0)
    meta = json.loads((d / "bag.json").read_text())
    assert meta["storage"] == ("rosbag1" if storage == "rosbag1" else "rosbag2")
    assert meta["topics"]["gps"]["messages"] == 20 and meta["topics"]["gps"]["rows"] == 19
    assert meta["clock_utc"] is True


def test_imported_drive_opens_with_the_drive_readers(tmp_path):
    from sequences.inspect_drive import drive_datum, summarize
    from sequences.kitti_raw import open_drive

    msgs, _, _ = gps_odom_messages("mcap")
    bag = write_bag(bag_path(tmp_path, "mcap"), "mcap", msgs)
    import_bag(bag, tmp_path / "drive")
    drive = open_drive(tmp_path / "drive")
    assert not drive.has_ground_truth and not drive.has_images
    assert drive.n_frames == 20 and drive.t_s[0] == pytest.approx(T0_NS / NS + 1e-6)
    datum = drive_datum(drive, drive.path)
    assert (datum.lat_deg, datum.lon_deg) == pytest.approx((LAT0, LON0), abs=1e-10)
    summary = summarize(drive)
    assert summary.sidecars == {"gps.csv": 19, "odometry.csv": 100}


@pytest.mark.parametrize("storage", STORAGES)
def test_twist_stamped_with_imu_yaw_rate(tmp_path, storage):
    m = Msgs(storage)
    msgs, twists, imu = [], [], []
    for k in range(40):  # IMU at 100 Hz, twist at 50 Hz between IMU samples
        t = T0_NS + k * NS // 100
        wz = 0.3 * np.sin(0.2 * k)
        msgs.append(("/imu/data", IMU_T, t, m.imu(t, wz)))
        imu.append((t, wz))
        if k % 2 == 1 and k < 39:
            tt = t + NS // 400
            msgs.append(("/cmd", TWIST_T, tt, m.twist_stamped(tt, 2.0 + 0.1 * k, 9.0)))
            twists.append((tt, 2.0 + 0.1 * k))
    bag = write_bag(bag_path(tmp_path, storage), storage, msgs)
    s = import_bag(bag, tmp_path / "drive", imu="/imu/data")
    assert s.topics == {"odometry": "/cmd", "imu": "/imu/data"}
    o = read_odometry_csv(tmp_path / "drive" / "odometry.csv")
    np.testing.assert_allclose(o.speed_mps, [v for _, v in twists], atol=5e-7)
    ti, wi = np.array([t - T0_NS for t, _ in imu]), np.array([w for _, w in imu])
    want = np.interp([t - T0_NS for t, _ in twists], ti, wi)  # the IMU's, not the twist's 9.0
    np.testing.assert_allclose(o.yaw_rate_radps, want, atol=5e-9)
    # Without --imu the twist's own angular.z is the yaw rate.
    import_bag(bag, tmp_path / "drive2")
    o2 = read_odometry_csv(tmp_path / "drive2" / "odometry.csv")
    assert np.all(o2.yaw_rate_radps == 9.0)


@pytest.mark.parametrize(
    ("storage", "kind"), [("mcap", "raw"), ("rosbag1", "png"), ("sqlite3", "bgr")]
)
def test_images_and_camera_info(tmp_path, storage, kind):
    from sequences.kitti_raw import open_drive

    m = Msgs(storage)
    rng = np.random.default_rng(1)
    K = np.array([[210.0, 0.0, 15.5], [0.0, 205.0, 9.25], [0.0, 0.0, 1.0]])
    imgs = [rng.integers(0, 256, (20, 32, 3), dtype=np.uint8) for _ in range(6)]
    msgs = [("/cam/info", INFO_T, T0_NS, m.camera_info(T0_NS, 32, 20, K, D=(0.1, 0, 0, 0, 0)))]
    for i, img in enumerate(imgs):
        t = T0_NS + i * NS // 10 + 7
        if kind == "png":
            msgs.append(("/cam/image", COMPRESSED_T, t, m.compressed_png(t, img)))
        else:
            enc = "bgr8" if kind == "bgr" else "rgb8"
            msgs.append(("/cam/image", IMAGE_T, t, m.image(t, img, enc)))
        msgs.append(("/odom", ODOM_T, t + 10, m.odometry(t + 10, 3.0, 0.0)))
    bag = write_bag(bag_path(tmp_path, storage), storage, msgs)
    s = import_bag(bag, tmp_path / "day" / "drive", image="/cam/image")
    assert s.topics["camera_info"] == "/cam/info"  # found by type
    assert any("distortion" in n for n in s.notes)
    drive = open_drive(tmp_path / "day" / "drive")
    assert drive.n_frames == 6
    np.testing.assert_array_equal(
        drive.frame_times_ns, [T0_NS + i * NS // 10 + 7 for i in range(6)]
    )
    for i, img in enumerate(imgs):
        np.testing.assert_array_equal(drive.image(i), img)
    np.testing.assert_allclose(drive.calib.K, K, rtol=1e-6)
    assert drive.calib.image_size_wh == (32, 20)
    # A second drive of the same camera shares the calibration; another camera is refused.
    import_bag(bag, tmp_path / "day" / "drive_b", image="/cam/image")
    other = write_bag(
        tmp_path / ("other.bag" if storage == "rosbag1" else "other"),
        storage,
        [("/cam/info", INFO_T, T0_NS, m.camera_info(T0_NS, 32, 20, 2 * K)), *msgs[1:]],
    )
    with pytest.raises(InputError, match="another camera"):
        import_bag(other, tmp_path / "day" / "drive_c", image="/cam/image")
    assert not (tmp_path / "day" / "drive_c").exists()
    assert read_calib_cam_to_cam(tmp_path / "day" / "calib_cam_to_cam.txt").K[0, 0] == 210.0


def test_list_topics_types_counts(tmp_path):
    msgs, _, _ = gps_odom_messages("sqlite3")
    bag = write_bag(bag_path(tmp_path, "sqlite3"), "sqlite3", msgs)
    topics = {t.topic: t for t in list_bag(bag)}
    assert set(topics) == {"/fix", "/odom"}
    assert (topics["/fix"].msgtype, topics["/fix"].count) == (GPS_T, 20)
    assert (topics["/odom"].msgtype, topics["/odom"].count) == (ODOM_T, 100)
    assert topics["/fix"].start_ns == T0_NS and topics["/fix"].end_ns == T0_NS + 19 * NS // 10


def test_clock_that_is_not_utc_is_shifted_and_flagged(tmp_path):
    m = Msgs("rosbag1")
    msgs = [
        ("/odom", ODOM_T, t, m.odometry(t, 1.0, 0.0)) for t in 47 * NS + np.arange(30) * NS // 50
    ]
    bag = write_bag(tmp_path / "sim.bag", "rosbag1", msgs)
    s = import_bag(bag, tmp_path / "drive")
    assert s.clock_offset_ns == NOMINAL_CLOCK_OFFSET_NS and s.datum is None
    o = read_odometry_csv(tmp_path / "drive" / "odometry.csv")
    assert o.t_s[0] == pytest.approx((NOMINAL_CLOCK_OFFSET_NS + 47 * NS) / NS, abs=1e-6)
    assert json.loads((tmp_path / "drive" / "bag.json").read_text())["clock_utc"] is False


# ----------------------------------------------------------------------------- bad input


def _refused(tmp_path, bag, match: str, **kw):
    with pytest.raises(InputError, match=match) as exc:
        import_bag(bag, tmp_path / "out", **kw)
    assert str(bag) in str(exc.value)
    assert "\n" not in str(exc.value)
    # Nothing half-written: no drive, no partial folder beside it.
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.partial")]
    return str(exc.value)


def test_not_a_bag(tmp_path):
    fake = tmp_path / "notes.bag"
    fake.write_text("not a bag\n")
    _refused(tmp_path, fake, "not a readable ROS 1 or ROS 2 bag")
    folder = tmp_path / "empty"
    folder.mkdir()
    _refused(tmp_path, folder, "not a readable ROS 1 or ROS 2 bag")
    _refused(tmp_path, tmp_path / "missing.bag", "does not exist")
    msgs, _, _ = gps_odom_messages("rosbag1")
    cut = write_bag(tmp_path / "cut.bag", "rosbag1", msgs)
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])  # a copy that stopped halfway
    _refused(tmp_path, cut, "not a readable ROS 1 or ROS 2 bag|damaged bag")


def test_unknown_topic_and_wrong_type(tmp_path):
    msgs, _, _ = gps_odom_messages("rosbag1", n_gps=4)
    bag = write_bag(tmp_path / "a.bag", "rosbag1", msgs)
    _refused(tmp_path, bag, r"topic /gnss \(--gps\) is not in the bag", gps="/gnss")
    _refused(
        tmp_path, bag, r"topic /odom \(--gps\) is nav_msgs/msg/Odometry, expected", gps="/odom"
    )
    _refused(tmp_path, bag, r"topic /fix \(--imu\) is sensor_msgs/msg/NavSatFix", imu="/fix")


def test_several_topics_of_a_type_ask_for_one(tmp_path):
    m = Msgs("mcap")
    msgs = []
    for k in range(5):
        t = T0_NS + k * NS // 10
        msgs.append(("/gps/a", GPS_T, t, m.navsatfix(t, LAT0, LON0, ALT0)))
        msgs.append(("/gps/b", GPS_T, t + 1, m.navsatfix(t + 1, LAT0, LON0, ALT0)))
        msgs.append(("/odom", ODOM_T, t + 2, m.odometry(t + 2, 1.0, 0.0)))
    bag = write_bag(tmp_path / "two", "mcap", msgs)
    line = _refused(tmp_path, bag, "2 topics of type sensor_msgs/msg/NavSatFix")
    assert "/gps/a, /gps/b" in line and "--gps" in line
    assert import_bag(bag, tmp_path / "ok", gps="/gps/b").topics["gps"] == "/gps/b"


@pytest.mark.parametrize("storage", ["rosbag1", "mcap"])
def test_messages_out_of_time_order(tmp_path, storage):
    m = Msgs(storage)
    stamps = T0_NS + np.array([0, 20, 40, 30, 60]) * NS // 1000
    # Logged in order, stamped out of order (message 3 is stamped before message 2).
    msgs = [
        ("/odom", ODOM_T, T0_NS + k * NS // 50, m.odometry(int(t), 1.0, 0.0))
        for k, t in enumerate(stamps)
    ]
    bag = write_bag(bag_path(tmp_path, storage), storage, msgs)
    _refused(tmp_path, bag, "topic /odom: message 3 .* out of time order")


def test_nan_fix_is_refused_but_a_nan_without_fix_is_left_out(tmp_path):
    m = Msgs("rosbag1")
    nan = float("nan")
    msgs = []
    for k in range(6):
        t = T0_NS + k * NS // 10
        status = -1 if k == 1 else 0
        lat = nan if k in (1, 4) else LAT0
        msgs.append(("/fix", GPS_T, t, m.navsatfix(t, lat, LON0, ALT0, status)))
        msgs.append(("/odom", ODOM_T, t + 5, m.odometry(t + 5, 1.0, 0.0)))
    bag = write_bag(tmp_path / "nan.bag", "rosbag1", msgs)
    line = _refused(tmp_path, bag, "topic /fix: message 4 .* has a fix .* latitude is nan")
    assert "status 0" in line
    # Without the NaN fix that claims a status, the NaN no-fix message is only counted.
    good = write_bag(
        tmp_path / "good.bag", "rosbag1", [r for r in msgs if r[2] != T0_NS + 4 * NS // 10]
    )
    s = import_bag(good, tmp_path / "drive")
    assert s.left_out["gps: fixes without a fix (status < 0)"] == 1 and s.rows["gps"] == 4


def test_values_the_readers_refuse_are_refused_at_import(tmp_path):
    m = Msgs("rosbag1")
    msgs = [
        (
            "/odom",
            ODOM_T,
            T0_NS + k * NS // 50,
            m.odometry(T0_NS + k * NS // 50, 1.0, 0.0 if k != 2 else 45.0),
        )
        for k in range(5)
    ]
    bag = write_bag(tmp_path / "deg.bag", "rosbag1", msgs)
    _refused(
        tmp_path, bag, r"topic /odom: column yaw_rate: 45.0 outside .* \(row 3 of odometry.csv\)"
    )


def test_cli_one_line_and_exit_2(tmp_path, capsys):
    from fusion.cli import main

    fake = tmp_path / "x.bag"
    fake.write_bytes(b"\x00" * 64)
    assert main(["import-bag", str(fake), "--out", str(tmp_path / "d"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1 and err[0].startswith("satfuse import-bag: error: ") and str(fake) in err[0]
    )
    msgs, _, _ = gps_odom_messages("rosbag1", n_gps=3)
    bag = write_bag(tmp_path / "ok.bag", "rosbag1", msgs)
    assert main(["import-bag", str(bag), "--list", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "/fix" in out and "sensor_msgs/msg/NavSatFix" in out and " 15 " in out


# ----------------------------------------------------------------------------- real bag


@pytest.mark.realdata
def test_real_jackal_bag(shared_data, tmp_path):
    from rosbags.highlevel import AnyReader

    bag = shared_data / "bags" / "jackal_imu_odom.bag"
    topics = {t.topic: t for t in list_bag(bag)}
    assert set(topics) == {"/imu/data", "/jackal_velocity_controller/odom"}
    assert topics["/imu/data"].count == 3061 and topics["/imu/data"].msgtype == IMU_T
    assert topics["/jackal_velocity_controller/odom"].count == 3060

    s = import_bag(bag, tmp_path / "jackal")
    assert s.datum is None and "gps" not in s.topics  # the bag has no GPS
    o = read_odometry_csv(tmp_path / "jackal" / "odometry.csv")
    assert len(o) == 3060
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == "/jackal_velocity_controller/odom"]
        speeds = [
            r.deserialize(raw, c.msgtype).twist.twist.linear.x for c, _, raw in r.messages(conns)
        ]
    np.testing.assert_allclose(o.speed_mps, speeds, rtol=0, atol=5e-7)
    assert np.ptp(o.speed_mps) > 0.1  # the robot moves: the comparison is not of zeros
