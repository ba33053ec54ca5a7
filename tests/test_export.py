"""``satfuse export`` and ``compare --export``: trajectories as GeoJSON, KML, GPX and CSV that
read back onto the TUM positions, with the 95 % ellipses of the covariance files, and open
in GDAL's readers (QGIS's)."""

from __future__ import annotations

import csv
import json
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from fusion.cli import main
from fusion.export import (
    CSV_HEADER,
    GPX_EXT_NS,
    GPX_NS,
    KML_NS,
    export_folder,
    export_trajectory,
    load_track,
    parse_formats,
)
from fusion.metrics import CHI2_2DOF_95
from fusion.outputs import covariance_path, write_method_files
from sequences.errors import ConfigError, InputError
from sequences.frames import Datum, enu_to_geodetic, geodetic_to_enu
from sequences.tum import read_tum, write_tum
from tests.drive_fixtures import DATUM, T0_NS, circle_poses, write_drive

N = 40
ALL = ("geojson", "kml", "gpx", "csv")


def _trajectory(n: int = N, seed: int = 0):
    """A 3 km east, 1 km north drive (so the meridian convergence is not negligible) with
    random SPD covariances; frame 5 has no covariance, frame 7 none for its yaw."""
    rng = np.random.default_rng(seed)
    t = T0_NS / 1e9 + 0.1 * np.arange(n)
    s = np.linspace(0.0, 1.0, n)
    poses = np.column_stack([3000.0 * s, 1000.0 * s**2, rng.uniform(-np.pi, np.pi, n)])
    A = rng.normal(size=(n, 3, 3)) * np.array([2.0, 1.0, 0.05])[:, None]
    cov = A @ np.swapaxes(A, 1, 2) + 1e-3 * np.eye(3)
    if n > 7:
        cov[5] = np.nan
        cov[7, 2, :] = cov[7, :, 2] = np.nan
    return t, poses, cov


@pytest.fixture()
def method_files(tmp_path):
    """``fused.tum`` + ``fused.cov.csv`` as compare writes them, and the arrays behind them."""
    t, poses, cov = _trajectory()
    write_method_files(tmp_path, t, {"fused": poses}, {"fused": cov}, DATUM)
    return tmp_path / "fused.tum", t, poses, cov


def _enu(lat, lon, alt=None) -> np.ndarray:
    alt = np.full(np.shape(lat), DATUM.alt_m) if alt is None else alt
    return geodetic_to_enu(np.asarray(lat), np.asarray(lon), np.asarray(alt), DATUM)


def _assert_positions(lat, lon, poses, alt=None) -> None:
    """Back to ENU about the datum: on the TUM positions within 1 mm (horizontally; up too
    where the altitude is given)."""
    e = _enu(lat, lon, alt)
    assert np.abs(e[:, :2] - poses[:, :2]).max() < 1e-3
    if alt is not None:
        assert np.abs(e[:, 2]).max() < 1e-3


def _compass_at(poses: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Clockwise-from-north azimuth, at each pose, of the direction ``angle_rad`` (ccw from
    the datum's east): found by stepping 1 m that way in the datum's ENU and looking from
    the pose's own ENU, independently of the exporter's convergence formula."""
    p = poses[:, :2]
    q = p + np.column_stack([np.cos(angle_rad), np.sin(angle_rad)])
    gp = enu_to_geodetic(p[:, 0], p[:, 1], np.zeros(len(p)), DATUM)
    gq = enu_to_geodetic(q[:, 0], q[:, 1], np.zeros(len(q)), DATUM)
    out = []
    for a, b in zip(gp, gq, strict=True):
        e, n, _ = geodetic_to_enu(b[0], b[1], b[2], Datum(*a))
        out.append(np.degrees(np.arctan2(e, n)))
    return np.asarray(out)


def _ang_diff(a, b, period: float) -> np.ndarray:
    d = np.mod(np.asarray(a, float) - np.asarray(b, float) + period / 2, period) - period / 2
    return np.abs(d)


def _expected_ellipses(cov: np.ndarray, poses: np.ndarray):
    """Semi-axes and azimuth of the 95 % ellipses from an eigen-decomposition of the
    covariance file's position blocks."""
    c = cov[:, :2, :2]
    ok = np.isfinite(c).all(axis=(1, 2))
    lam, vec = np.linalg.eigh(np.where(ok[:, None, None], c, np.eye(2)))
    major = np.where(ok, np.sqrt(CHI2_2DOF_95 * lam[:, 1]), np.nan)
    minor = np.where(ok, np.sqrt(CHI2_2DOF_95 * lam[:, 0]), np.nan)
    angle = np.arctan2(vec[:, 1, 1], vec[:, 0, 1])
    return major, minor, _compass_at(poses, angle), ok


def _iso(t_s: np.ndarray) -> list[str]:
    ms = np.round(np.asarray(t_s) * 1e3).astype(np.int64).astype("datetime64[ms]")
    return [s + "Z" for s in np.datetime_as_string(ms, unit="ms")]


def _floats(values) -> np.ndarray:
    return np.array([np.nan if v in (None, "") else float(v) for v in values])


# --- GeoJSON -------------------------------------------------------------------------------


def test_geojson_reads_back_onto_the_tum_positions(method_files, tmp_path):
    tum, t, poses, cov = method_files
    _, paths = export_trajectory(tum, ["geojson"])
    assert paths == [tmp_path / "fused.geojson"]
    fc = json.loads(paths[0].read_text())
    assert fc["type"] == "FeatureCollection" and "crs" not in fc  # RFC 7946: WGS-84 only
    line, *points = fc["features"]
    assert line["geometry"]["type"] == "LineString" and line["properties"]["kind"] == "track"
    assert [p["geometry"]["type"] for p in points] == ["Point"] * N
    lon, lat, alt = np.array(line["geometry"]["coordinates"]).T  # lon, lat order
    _assert_positions(lat, lon, poses, alt)
    pts = np.array([p["geometry"]["coordinates"] for p in points])
    np.testing.assert_array_equal(pts, np.column_stack([lon, lat, alt]))
    w, s, e, n = fc["bbox"]
    assert w == lon.min() and e == lon.max() and s == lat.min() and n == lat.max()
    props = [p["properties"] for p in points]
    assert [p["index"] for p in props] == list(range(N))
    assert [p["time"] for p in props] == _iso(t)
    assert line["properties"]["time_start"] == _iso(t)[0]
    np.testing.assert_allclose([p["t"] for p in props], t, rtol=0, atol=1e-6)
    np.testing.assert_allclose([p["yaw"] for p in props], poses[:, 2], atol=1e-9)
    heading = [p["heading_deg"] for p in props]
    assert _ang_diff(heading, _compass_at(poses, poses[:, 2]), 360).max() < 1e-4
    # The exporter applies the meridian convergence: 3 km east it is about 0.02 deg.
    assert _ang_diff(heading, 90 - np.degrees(poses[:, 2]), 360).max() > 0.01


def test_geojson_ellipses_equal_those_of_the_covariance_file(method_files):
    tum, _, poses, cov = method_files
    _, (path,) = export_trajectory(tum, ["geojson"])
    props = [f["properties"] for f in json.loads(path.read_text())["features"][1:]]
    major, minor, azimuth, ok = _expected_ellipses(cov, poses)
    assert not ok[5] and ok[7]  # frame 7 lacks only the yaw covariance
    got = {k: _floats(p[k] for p in props) for k in CSV_HEADER[7:]}
    np.testing.assert_allclose(got["ellipse95_major_m"], major, atol=2e-6)
    np.testing.assert_allclose(got["ellipse95_minor_m"], minor, atol=2e-6)
    assert np.isnan(got["ellipse95_azimuth_deg"][5])
    assert _ang_diff(got["ellipse95_azimuth_deg"][ok], azimuth[ok], 180).max() < 1e-3
    assert np.all(
        (got["ellipse95_azimuth_deg"][ok] >= 0) & (got["ellipse95_azimuth_deg"][ok] < 180)
    )


def test_a_circular_covariance_and_a_trajectory_without_one(tmp_path):
    t, poses, _ = _trajectory(5)
    cov = np.tile(np.diag([4.0, 4.0, 0.01]), (5, 1, 1))
    write_method_files(tmp_path, t, {"a": poses, "b": poses}, {"a": cov, "b": None}, DATUM)
    a = load_track(tmp_path / "a.tum")
    np.testing.assert_allclose(a.major_m, np.sqrt(CHI2_2DOF_95 * 4.0))
    np.testing.assert_allclose(a.minor_m, a.major_m)
    b = load_track(tmp_path / "b.tum")
    assert not b.has_cov and np.isnan(b.major_m).all()
    _, (path,) = export_trajectory(tmp_path / "b.tum", ["geojson"])
    props = json.loads(path.read_text())["features"][1]["properties"]
    assert props["ellipse95_major_m"] is None and props["heading_deg"] is not None


# --- KML, GPX, CSV -------------------------------------------------------------------------


def test_kml_parses_with_etree_onto_the_tum_positions(method_files, tmp_path):
    tum, t, poses, cov = method_files
    _, (path,) = export_trajectory(tum, ["kml"], out=tmp_path / "x" / "track.kml")
    assert path == tmp_path / "x" / "track.kml"
    k = {"k": KML_NS}
    root = ET.parse(path).getroot()
    assert root.tag == f"{{{KML_NS}}}kml"
    line = root.find("k:Document/k:Placemark/k:LineString/k:coordinates", k).text.split()
    lon, lat = np.array([c.split(",") for c in line], float).T
    _assert_positions(lat, lon, poses)
    marks = root.findall("k:Document/k:Folder/k:Placemark", k)
    assert [m.find("k:name", k).text for m in marks] == [str(i) for i in range(N)]
    assert [m.find("k:TimeStamp/k:when", k).text for m in marks] == _iso(t)
    plon, plat = np.array(
        [m.find("k:Point/k:coordinates", k).text.split(",") for m in marks], float
    ).T
    _assert_positions(plat, plon, poses)
    fields = [
        {d.get("name"): d.text for d in m.findall("k:ExtendedData/k:SchemaData/k:SimpleData", k)}
        for m in marks
    ]
    assert [f["t"] for f in fields] == [f"{v:.9f}" for v in t]
    major, *_ = _expected_ellipses(cov, poses)
    np.testing.assert_allclose(
        _floats(f.get("ellipse95_major_m") for f in fields), major, atol=2e-6
    )


def test_gpx_parses_with_etree_and_gpxpy_onto_the_tum_positions(method_files):
    import gpxpy

    tum, t, poses, cov = method_files
    _, (path,) = export_trajectory(tum, ["gpx"])
    g = {"g": GPX_NS, "s": GPX_EXT_NS}
    root = ET.parse(path).getroot()
    assert root.tag == f"{{{GPX_NS}}}gpx" and root.get("version") == "1.1"
    pts = root.findall("g:trk/g:trkseg/g:trkpt", g)
    lat = np.array([p.get("lat") for p in pts], float)
    lon = np.array([p.get("lon") for p in pts], float)
    _assert_positions(lat, lon, poses)
    assert [p.find("g:time", g).text for p in pts] == _iso(t)
    heading = [float(p.find("g:extensions/s:heading_deg", g).text) for p in pts]
    assert _ang_diff(heading, _compass_at(poses, poses[:, 2]), 360).max() < 1e-4

    gpx = gpxpy.parse(path.read_text())
    (seg,) = gpx.tracks[0].segments
    assert len(seg.points) == N
    _assert_positions([p.latitude for p in seg.points], [p.longitude for p in seg.points], poses)
    got = np.array([p.time.timestamp() for p in seg.points])
    assert np.abs(got - t).max() < 6e-4  # millisecond times


def test_csv_reads_back_onto_the_tum_positions(method_files, tmp_path):
    tum, t, poses, cov = method_files
    _, (path,) = export_trajectory(tum, ["csv"])
    assert path == tmp_path / "fused.wgs84.csv"
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_HEADER and len(rows) == N
    col = {k: [r[k] for r in rows] for k in CSV_HEADER}
    _assert_positions(_floats(col["lat"]), _floats(col["lon"]), poses, _floats(col["alt"]))
    assert col["time"] == _iso(t)
    # t is written as the TUM file writes it, so rows join on its text.
    tum_t = [line.split()[0] for line in tum.read_text().splitlines()[1:]]
    assert col["t"] == tum_t
    major, minor, _, ok = _expected_ellipses(cov, poses)
    assert col["ellipse95_major_m"][5] == "" and col["ellipse95_azimuth_deg"][5] == ""
    np.testing.assert_allclose(_floats(col["ellipse95_minor_m"]), minor, atol=2e-6)


def test_relative_times_are_kept_as_seconds_without_calendar_times(tmp_path):
    _, poses, _ = _trajectory(6)
    tum = tmp_path / "vo.tum"
    write_tum(tum, 0.5 * np.arange(6), poses, DATUM)
    track, paths = export_trajectory(tum, ALL)
    assert not track.absolute_time
    fc = json.loads(paths[0].read_text())
    assert all(f["properties"].get("time") is None for f in fc["features"])
    assert [f["properties"]["t"] for f in fc["features"][1:]] == [0.5 * i for i in range(6)]
    assert "TimeStamp" not in paths[1].read_text() and "TimeSpan" not in paths[1].read_text()
    assert "<time>" not in paths[2].read_text()
    rows = list(csv.DictReader(open(paths[3], newline="")))
    assert {r["time"] for r in rows} == {""} and rows[2]["t"] == "1.000000000"


# --- GDAL (QGIS's readers) -----------------------------------------------------------------


def _wkb_xy(wkb: bytes) -> np.ndarray:
    """(K, 2) x/y of a little-endian WKB Point or LineString (2-D or 3-D, ISO or EWKB)."""
    order, gtype = struct.unpack_from("<BI", wkb)
    assert order == 1
    dim = 3 if (gtype & 0x80000000 or gtype // 1000 == 1) else 2
    base = (gtype & 0xFFFF) % 1000
    if base == 1:
        return np.array(struct.unpack_from(f"<{dim}d", wkb, 5)[:2])[None]
    assert base == 2, gtype
    (n,) = struct.unpack_from("<I", wkb, 5)
    return np.array(struct.unpack_from(f"<{n * dim}d", wkb, 9)).reshape(n, dim)[:, :2]


def _ogr(path: Path, **kw):
    import pyogrio.raw

    meta, _, geom, fields = pyogrio.raw.read(path, **kw)
    return meta, geom, dict(zip(meta["fields"], fields, strict=True))


def test_the_files_open_in_gdal_as_qgis_opens_them(method_files, tmp_path):
    import pyogrio

    tum, t, poses, cov = method_files
    _, paths = export_trajectory(tum, ALL, out=tmp_path / "out")
    by = {p.suffix: p for p in paths}
    major, *_ = _expected_ellipses(cov, poses)

    meta, geom, f = _ogr(by[".geojson"])
    assert meta["crs"] == "EPSG:4326" and len(geom) == N + 1
    lon, lat = _wkb_xy(geom[0]).T
    _assert_positions(lat, lon, poses)
    lon, lat = np.concatenate([_wkb_xy(g) for g in geom[1:]]).T
    _assert_positions(lat, lon, poses)
    np.testing.assert_allclose(f["ellipse95_major_m"][1:], major, atol=2e-6)
    assert list(f["time"][1:].astype("datetime64[ms]").astype(str)) == [s[:-1] for s in _iso(t)]

    # KML: QGIS reads it through the LIBKML driver, the Schema's fields as attributes.
    assert [row[0] for row in pyogrio.list_layers(by[".kml"])] == ["fused", "poses"]
    _, geom, f = _ogr(by[".kml"], layer="poses")
    lon, lat = np.concatenate([_wkb_xy(g) for g in geom]).T
    _assert_positions(lat, lon, poses)
    np.testing.assert_allclose(f["t"], t, atol=1e-6)
    np.testing.assert_allclose(f["ellipse95_major_m"], major, atol=2e-6)
    assert list(f["timestamp"].astype(str)) == [s[:-1] for s in _iso(t)]
    _, geom, _ = _ogr(by[".kml"], layer="fused")
    lon, lat = _wkb_xy(geom[0]).T
    _assert_positions(lat, lon, poses)

    # GDAL reads the extensions under its own ogr prefix as fields, without options.
    _, geom, f = _ogr(by[".gpx"], layer="track_points")
    np.testing.assert_allclose(f["ogr_ellipse95_major_m"], major, atol=2e-6)
    assert _ang_diff(f["ogr_heading_deg"], _compass_at(poses, poses[:, 2]), 360).max() < 1e-4
    lon, lat = np.concatenate([_wkb_xy(g) for g in geom]).T
    _assert_positions(lat, lon, poses)
    assert list(f["time"].astype(str)) == [s[:-1] for s in _iso(t)]

    meta, geom, f = _ogr(by[".csv"], X_POSSIBLE_NAMES="lon", Y_POSSIBLE_NAMES="lat")
    assert meta["geometry_type"] == "Point"
    lon, lat = np.concatenate([_wkb_xy(g) for g in geom]).T
    _assert_positions(lat, lon, poses)


# --- where the files go, the command line, compare --export --------------------------------


def test_formats_and_output_paths(method_files, tmp_path):
    tum, *_ = method_files
    assert parse_formats("GeoJSON, kml,geojson") == ("geojson", "kml")
    for bad in ("shp", "", "geojson,shp"):
        with pytest.raises(ConfigError, match="--format"):
            parse_formats(bad)
    _, paths = export_trajectory(tum, ["gpx", "csv"], out=tmp_path / "several")
    assert paths == [tmp_path / "several" / "fused.gpx", tmp_path / "several" / "fused.wgs84.csv"]
    (tmp_path / "dir").mkdir()
    _, paths = export_trajectory(tum, ["kml"], out=tmp_path / "dir")
    assert paths == [tmp_path / "dir" / "fused.kml"]
    # A folder holding gps.tum and a drive's gps.csv: the export leaves the sidecar alone.
    write_tum(tmp_path / "dir" / "gps.tum", *read_tum(tum))
    (tmp_path / "dir" / "gps.csv").write_text("t,lat,lon,alt,sigma_h\n")
    written = export_folder(tmp_path / "dir", ["csv"])
    assert tmp_path / "dir" / "gps.wgs84.csv" in written
    assert (tmp_path / "dir" / "gps.csv").read_text() == "t,lat,lon,alt,sigma_h\n"


def test_cli_export_with_the_drive_datum(tmp_path, capsys):
    poses = circle_poses(30)
    drive = write_drive(tmp_path, poses)
    tum = tmp_path / "plain.tum"
    write_tum(tum, T0_NS / 1e9 + 0.1 * np.arange(30), poses, None)  # no datum line
    out = tmp_path / "track.geojson"
    assert main(["export", str(tum), "--datum-from", str(drive), "--format", "geojson",
                 "--out", str(out)]) == 0  # fmt: skip
    assert capsys.readouterr().out.split() == [str(out)]
    lon, lat, alt = np.array(
        json.loads(out.read_text())["features"][0]["geometry"]["coordinates"]
    ).T
    _assert_positions(lat, lon, poses, alt)
    # Without a datum line the drive is needed.
    assert main(["export", str(tum), "--format", "kml"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no datum" in err and str(tum) in err
    assert not tum.with_suffix(".kml").exists()


def test_export_help_tells_it_from_export_drive(capsys):
    for cmd, other in (("export", "export-drive"), ("export-drive", "export")):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        assert f"`satfuse {other}`" in " ".join(capsys.readouterr().out.split())


@pytest.mark.slow
def test_compare_export_writes_every_method(tmp_path, capsys):
    drive = write_drive(tmp_path, circle_poses(60))
    assert main(["sensors", "--drive", str(drive), "--gps", "consumer", "--seed", "0"]) == 0
    out = tmp_path / "compare"
    argv = ["compare", "--drive", str(drive), "--out", str(out), "--no-crossview"]
    # A bad format is refused before the methods run.
    assert main([*argv, "--export", "geojson,shp"]) == 2
    assert "shp" in capsys.readouterr().err and not out.exists()
    assert main([*argv, "--export", "geojson,gpx"]) == 0
    tums = sorted(out.glob("*.tum"))
    assert {"fused_batch.tum", "ground_truth.tum"} <= {p.name for p in tums}
    for tum in tums:
        t, poses, datum = read_tum(tum)
        assert datum is not None
        fc = json.loads(tum.with_suffix(".geojson").read_text())
        assert len(fc["features"]) == len(t) + 1
        lon, lat, alt = np.array(fc["features"][0]["geometry"]["coordinates"]).T
        _assert_positions(lat, lon, poses, alt)
        has_cov = covariance_path(tum).is_file()
        assert (fc["features"][1]["properties"]["ellipse95_major_m"] is not None) == has_cov
        assert tum.with_suffix(".gpx").is_file()
    assert f"{2 * len(tums)} files (geojson, gpx)" in capsys.readouterr().out


# --- bad input: one clear line, nothing written --------------------------------------------


def _no_outputs(folder: Path) -> bool:
    return not any(p.suffix in (".geojson", ".kml", ".gpx", ".html") for p in folder.iterdir())


def test_missing_trajectory(tmp_path):
    with pytest.raises(InputError, match="trajectory file is missing"):
        export_trajectory(tmp_path / "none.tum", ["geojson"])
    with pytest.raises(InputError, match="no \\*.tum"):
        export_folder(tmp_path, ["geojson"])


def test_drive_without_datum(tmp_path, capsys):
    import shutil

    drive = write_drive(tmp_path, circle_poses(3), images=True)
    shutil.rmtree(drive / "oxts")  # images only: no ground truth, no gps.csv
    t, poses, _ = _trajectory(5)
    write_tum(tmp_path / "a.tum", t, poses, None)
    code = main(["export", str(tmp_path / "a.tum"), "--datum-from", str(drive), "--format", "csv"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert f"{drive}: the drive has no datum" in err
    assert not (tmp_path / "a.wgs84.csv").exists()


def test_datum_of_another_drive_is_refused(method_files, tmp_path):
    tum, *_ = method_files
    other = Datum(DATUM.lat_deg + 0.01, DATUM.lon_deg, DATUM.alt_m)
    with pytest.raises(InputError, match="is not drive X's") as e:
        export_trajectory(tum, ["geojson"], datum=other, datum_from="drive X")
    assert "1112" in str(e.value)  # metres apart
    export_trajectory(tum, ["geojson"], datum=DATUM)  # the same datum passes
    with pytest.raises(InputError, match="no poses"):
        (tmp_path / "empty.tum").write_text(DATUM.as_comment() + "\n")
        export_trajectory(tmp_path / "empty.tum", ["geojson"])


def test_covariance_rows_that_do_not_match(method_files, tmp_path):
    tum, *_ = method_files
    cov_file = covariance_path(tum)
    lines = cov_file.read_text().splitlines()
    cov_file.write_text("\n".join(lines[:-1]) + "\n")  # one row short
    with pytest.raises(InputError, match=f"{N - 1} covariance rows for the {N} poses"):
        export_trajectory(tum, ["geojson"])
    shifted = lines[3].split(",")
    shifted[0] = f"{float(shifted[0]) + 0.05:.9f}"
    cov_file.write_text("\n".join([*lines[:3], ",".join(shifted), *lines[4:]]) + "\n")
    with pytest.raises(InputError, match="but pose 3 of fused.tum") as e:
        export_trajectory(tum, ["geojson", "kml"])
    assert e.value.line == 4 and e.value.path == cov_file
    bad = lines[2].split(",")
    bad[1], bad[4] = "1.0", "-2.0"  # cov_ee 1, cov_nn -2: not a covariance
    cov_file.write_text("\n".join([*lines[:2], ",".join(bad), *lines[3:]]) + "\n")
    with pytest.raises(InputError, match="not positive semi-definite") as e:
        export_trajectory(tum, ["geojson"])
    assert e.value.line == 3
    cov_file.write_text("t,cov_ee\n1,2\n")
    with pytest.raises(InputError, match="wrong header"):
        export_trajectory(tum, ["csv"])
    assert _no_outputs(tmp_path) and not (tmp_path / "fused.wgs84.csv").exists()


# --- the browser page ----------------------------------------------------------------------


def test_html_page_embeds_the_geojson_and_a_local_leaflet(method_files, tmp_path):
    tum, t, poses, _ = method_files
    with pytest.raises(InputError, match="no leaflet.js"):
        export_trajectory(tum, ["geojson"], leaflet=tmp_path / "nowhere")
    assert _no_outputs(tmp_path)
    with pytest.raises(ConfigError, match="add geojson"):
        export_trajectory(tum, ["kml"], leaflet=tmp_path)
    dist = tmp_path / "npm" / "node_modules" / "leaflet" / "dist"
    dist.mkdir(parents=True)
    (dist / "leaflet.js").write_text("")
    (dist / "leaflet.css").write_text("")
    _, paths = export_trajectory(tum, ["geojson"], leaflet=tmp_path / "npm")
    html = paths[-1].read_text()
    assert paths[-1] == tmp_path / "fused.html"
    assert f'src="{dist.resolve().as_uri()}/leaflet.js"' in html and "http" not in html
    data = json.loads(html.split("const data = ", 1)[1].split(";\n", 1)[0])
    assert data == json.loads(paths[0].read_text())


@pytest.mark.slow
def test_the_page_draws_the_track_in_a_headless_browser(tmp_path):
    """Chromium draws the exported GeoJSON with Leaflet where it belongs: an east-then-north
    L, 200 m by 100 m, comes out as a 2:1 L whose corner is at the bottom right."""
    import os
    import shutil
    import subprocess

    from PIL import Image

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    leaflet = os.environ.get("SATFUSE_LEAFLET")
    if chromium is None or not leaflet:
        pytest.skip("needs chromium on PATH and SATFUSE_LEAFLET (an `npm install leaflet` folder)")
    east = np.column_stack([np.linspace(0, 200, 41), np.zeros(41), np.zeros(41)])
    north = np.column_stack([np.full(20, 200.0), np.linspace(5, 100, 20), np.full(20, np.pi / 2)])
    poses = np.vstack([east, north])
    write_tum(tmp_path / "l.tum", T0_NS / 1e9 + 0.1 * np.arange(len(poses)), poses, DATUM)
    _, paths = export_trajectory(tmp_path / "l.tum", ["geojson"], leaflet=leaflet)
    shot = tmp_path / "shot.png"
    subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
         f"--screenshot={shot}", "--window-size=800,600", "--virtual-time-budget=5000",
         paths[-1].as_uri()],
        check=True, capture_output=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    rgb = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    rgb[-30:] = rgb[:, :60] = 255  # leave out the attribution and the controls
    blue = np.abs(rgb - [31, 119, 180]).sum(axis=2) < 60  # the pose markers
    rows, cols = np.nonzero(blue)
    assert rows.size > 100
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    # Web Mercator keeps the ground's aspect: 200 m east by 100 m north.
    assert abs((c1 - c0) / (r1 - r0) - 2.0) < 0.15
    rm, cm = (r0 + r1) // 2, (c0 + c1) // 2
    assert blue[rm:, c0:cm].any() and blue[r0:rm, cm:].any()  # bottom edge, right edge
    assert not blue[r0 : rm - 5, c0 : cm - 5].any()  # nothing up and left of the L
