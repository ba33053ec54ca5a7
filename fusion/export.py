"""Trajectories out for map viewers: a TUM file (and its ``.cov.csv``) as GeoJSON, KML, GPX
or CSV in WGS-84 latitude and longitude.

Positions: each pose's ENU (east, north, up = 0) about the datum through
:func:`sequences.frames.enu_to_geodetic` (pymap3d), the conversion every other reader and
writer uses; latitude and longitude carry 9 decimals (0.1 mm), the altitude is the
ellipsoidal height of the ENU plane's point. The datum is the TUM file's own
``# datum`` line, or the drive's (:func:`sequences.inspect_drive.drive_datum`) for a TUM
file written without one; where both exist they must agree.

Heading: ``heading_deg`` clockwise from true north at the point (the map convention), from
the file's yaw (counter-clockwise from the datum's east) with the meridian convergence
between the datum and the point applied; ``yaw`` keeps the file's value.

Times: TUM times at or after 1990 (:data:`sequences.sidecars.MIN_EPOCH_S`) are UTC seconds
since the Unix epoch and become ISO 8601 UTC times to the millisecond; earlier times are
relative (a tool's seconds since its start) and no calendar time is made up for them:
``t`` keeps the seconds, the ``time`` fields are left out (GPX ``time``, KML
``TimeStamp``) or empty (GeoJSON null, CSV empty).

Uncertainty, where a ``NAME.cov.csv`` lies beside ``NAME.tum`` (:mod:`fusion.outputs`):
the 95 % position ellipse of each pose, the region a 2-D Gaussian error falls in with
probability 0.95 (squared Mahalanobis radius ``-2 ln 0.05`` = 5.991):
``ellipse95_major_m`` / ``ellipse95_minor_m`` semi-axes in metres and
``ellipse95_azimuth_deg`` the major axis' direction clockwise from true north in [0, 180).
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sequences.errors import ConfigError, InputError
from sequences.frames import Datum, enu_to_geodetic, geodetic_to_enu, heading_local_to_datum
from sequences.io import atomic_write
from sequences.sidecars import MIN_EPOCH_S
from sequences.tum import read_tum

from .metrics import CHI2_2DOF_95
from .outputs import covariance_path, read_method_covariance

#: format name -> file suffix; the CSV's is not ``.csv`` so that ``gps.tum`` and
#: ``crossview.tum`` never write over a drive's ``gps.csv`` or ``crossview.csv``
SUFFIXES = {"geojson": ".geojson", "kml": ".kml", "gpx": ".gpx", "csv": ".wgs84.csv"}
FORMATS = tuple(SUFFIXES)
#: the per-pose fields every format carries (CSV columns, GeoJSON / KML / GPX properties)
CSV_HEADER = (
    "t",
    "time",
    "lat",
    "lon",
    "alt",
    "yaw",
    "heading_deg",
    "ellipse95_major_m",
    "ellipse95_minor_m",
    "ellipse95_azimuth_deg",
)
#: the fields besides position and time that KML's ExtendedData and GPX's extensions carry
_POSE_FIELDS = ("t", "yaw", "heading_deg", *CSV_HEADER[7:])
KML_NS = "http://www.opengis.net/kml/2.2"
GPX_NS = "http://www.topografix.com/GPX/1/1"
#: namespace of the GPX ``<extensions>`` children (GPX 1.1 has no heading or ellipse field):
#: GDAL's, under its ``ogr`` prefix, as GDAL writes attributes; its GPX reader (QGIS's)
#: reads track points' extensions under that prefix only.
GPX_EXT_NS = "http://osgeo.org/gdal"
#: a datum given by the drive may differ from the TUM file's by the file's rounding only
_DATUM_TOL_M = 1e-3
#: relative size of a negative covariance eigenvalue taken as rounding, not as bad input
_EIG_TOL = 1e-9


@dataclass(frozen=True)
class GeoTrack:
    """One trajectory in WGS-84: arrays of shape (N,); ellipse fields NaN where unknown."""

    name: str
    datum: Datum
    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    yaw_rad: np.ndarray  # as in the TUM file: counter-clockwise from the datum's east
    heading_deg: np.ndarray  # clockwise from true north at the point
    major_m: np.ndarray
    minor_m: np.ndarray
    azimuth_deg: np.ndarray
    has_cov: bool

    @property
    def absolute_time(self) -> bool:
        """Whether the times are UTC seconds since the epoch (else relative seconds)."""
        return bool(self.t_s.size) and float(self.t_s.min()) >= MIN_EPOCH_S

    def times_utc(self) -> list[str | None]:
        """ISO 8601 UTC time of each pose to the millisecond (the resolution GDAL and so
        QGIS keep; ``t`` keeps the file's), None for relative times."""
        if not self.absolute_time:
            return [None] * self.t_s.size
        ms = np.round(self.t_s * 1e3).astype(np.int64).astype("datetime64[ms]")
        return [s + "Z" for s in np.datetime_as_string(ms, unit="ms")]

    @functools.cached_property
    def rows(self) -> list[dict]:
        """One dict per pose, keyed by :data:`CSV_HEADER`; None where a value is unknown
        (made once, shared by every format)."""
        times = self.times_utc()
        cols = {
            "t": (self.t_s, 9),
            "lat": (self.lat_deg, 9),
            "lon": (self.lon_deg, 9),
            "alt": (self.alt_m, 4),
            "yaw": (self.yaw_rad, 9),
            "heading_deg": (self.heading_deg, 6),
            "ellipse95_major_m": (self.major_m, 6),
            "ellipse95_minor_m": (self.minor_m, 6),
            "ellipse95_azimuth_deg": (self.azimuth_deg, 4),
        }
        out = []
        for i in range(self.t_s.size):
            row: dict = {"time": times[i]}
            for key, (a, digits) in cols.items():
                v = float(a[i])
                row[key] = round(v, digits) if math.isfinite(v) else None
            out.append({k: row[k] for k in CSV_HEADER})
        return out


def parse_formats(text: str) -> tuple[str, ...]:
    """``"geojson,kml"`` -> ``("geojson", "kml")``; an unknown or empty list is a ConfigError."""
    names = [s.strip().lower() for s in text.split(",") if s.strip()]
    bad = [n for n in names if n not in SUFFIXES]
    if bad or not names:
        raise ConfigError(
            f"--format: unknown format {', '.join(bad) or repr(text)} "
            f"(choose from {', '.join(FORMATS)}, comma-separated)"
        )
    return tuple(dict.fromkeys(names))


def ellipse95(cov_en: np.ndarray, path: Path | str = "covariance") -> tuple[np.ndarray, ...]:
    """Semi-axes (m) and major-axis angle (rad, counter-clockwise from east) of the 95 %
    ellipses of (N, 2, 2) east/north covariances; NaN where a cell is NaN. A covariance
    with a clearly negative eigenvalue raises InputError naming ``path`` and the row."""
    c = np.asarray(cov_en, dtype=float)
    a, b, d = c[:, 0, 0], 0.5 * (c[:, 0, 1] + c[:, 1, 0]), c[:, 1, 1]
    mean, half = 0.5 * (a + d), np.hypot(0.5 * (a - d), b)
    lam_max, lam_min = mean + half, mean - half
    bad = np.isfinite(lam_min) & (lam_min < -_EIG_TOL * np.maximum(np.abs(lam_max), 1e-300))
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(
            path,
            f"position covariance is not positive semi-definite (eigenvalue {lam_min[i]:.3g} m^2)",
            i + 2,  # header row first
        )
    major = np.sqrt(CHI2_2DOF_95 * np.maximum(lam_max, 0.0))
    minor = np.sqrt(CHI2_2DOF_95 * np.maximum(lam_min, 0.0))
    angle = 0.5 * np.arctan2(2.0 * b, a - d)
    return major, minor, angle


def _compass_deg(angle_rad: np.ndarray, period_deg: float) -> np.ndarray:
    """Counter-clockwise from east (rad) -> clockwise from north (deg) in [0, period)."""
    return np.mod(90.0 - np.degrees(angle_rad), period_deg)


def _resolve_datum(tum: Path, own: Datum | None, given: Datum | None, given_from: str) -> Datum:
    if own is None and given is None:
        raise InputError(
            tum, "no datum: the file has no '# datum LAT LON ALT' line; give --datum-from DRIVE"
        )
    if given is None:
        return own
    if own is None:
        return given
    off = geodetic_to_enu(given.lat_deg, given.lon_deg, given.alt_m, own)
    if float(np.linalg.norm(off)) > _DATUM_TOL_M:
        raise InputError(
            tum,
            f"its datum ({own.lat_deg:.7f} {own.lon_deg:.7f} {own.alt_m:.2f}) is not "
            f"{given_from}'s ({given.lat_deg:.7f} {given.lon_deg:.7f} {given.alt_m:.2f}), "
            f"{np.linalg.norm(off):.1f} m apart: its positions are about its own datum",
        )
    return own


def _matching_covariance(cov_path: Path, t_s: np.ndarray, tum: Path) -> np.ndarray:
    """The (N, 2, 2) position covariances of ``cov_path``, whose rows must be the TUM rows'."""
    t_cov, cov = read_method_covariance(cov_path)
    if t_cov.shape != t_s.shape:
        raise InputError(
            cov_path, f"{t_cov.size} covariance rows for the {t_s.size} poses of {tum.name}"
        )
    # Both files write the time with 9 decimals, so a row pairs with its pose exactly.
    off = np.flatnonzero(np.abs(t_cov - t_s) > 1e-6)
    if off.size:
        i = int(off[0])
        raise InputError(
            cov_path, f"t={t_cov[i]:.9f} but pose {i + 1} of {tum.name} is at t={t_s[i]:.9f}", i + 2
        )
    return cov[:, :2, :2]


def load_track(
    tum_path: str | Path,
    datum: Datum | None = None,
    datum_from: str = "the drive",
) -> GeoTrack:
    """A TUM trajectory (and its ``.cov.csv`` where that file exists) as a
    :class:`GeoTrack`. ``datum`` (e.g. the drive's, named ``datum_from`` in messages) is
    needed where the file has no datum line and must agree with it where it has one."""
    tum = Path(tum_path)
    t, poses, own = read_tum(tum)
    if t.size == 0:
        raise InputError(tum, "no poses in the trajectory file")
    if not (np.isfinite(t).all() and np.isfinite(poses).all()):
        i = int(np.argmin(np.isfinite(np.column_stack([t, poses])).all(axis=1)))
        raise InputError(tum, f"pose {i + 1} has a non-finite value")
    d = _resolve_datum(tum, own, datum, datum_from)
    x, y, yaw = poses[:, 0], poses[:, 1], poses[:, 2]
    geo = enu_to_geodetic(x, y, np.zeros_like(x), d)
    lat, lon = geo[:, 0], geo[:, 1]
    yaw_local = heading_local_to_datum(yaw, lat, lon, d, inverse=True)
    nan = np.full(t.shape, np.nan)
    major, minor, azimuth = nan, nan, nan
    cov_path = covariance_path(tum)
    has_cov = cov_path.is_file()
    if has_cov:
        major, minor, angle = ellipse95(_matching_covariance(cov_path, t, tum), cov_path)
        angle_local = heading_local_to_datum(angle, lat, lon, d, inverse=True)
        azimuth = np.where(np.isfinite(major), _compass_deg(angle_local, 180.0), np.nan)
    return GeoTrack(
        name=tum.stem,
        datum=d,
        t_s=t,
        lat_deg=lat,
        lon_deg=lon,
        alt_m=geo[:, 2],
        yaw_rad=yaw,
        heading_deg=_compass_deg(yaw_local, 360.0),
        major_m=major,
        minor_m=minor,
        azimuth_deg=azimuth,
        has_cov=has_cov,
    )


def to_geojson(track: GeoTrack) -> dict:
    """RFC 7946 FeatureCollection: the track as one LineString feature, then one Point
    feature per pose with :data:`CSV_HEADER`'s fields (less lat/lon/alt, which are its
    coordinates) as properties. Positions are ``[lon, lat, alt]``."""
    rows = track.rows
    coords = [[r["lon"], r["lat"], r["alt"]] for r in rows]
    times = [r["time"] for r in rows]
    line = {
        "type": "Feature",
        "geometry": {"type": "LineString", "coordinates": coords},
        "properties": {
            "name": track.name,
            "kind": "track",
            "poses": len(rows),
            "time_start": times[0],
            "time_end": times[-1],
            "datum_lat": track.datum.lat_deg,
            "datum_lon": track.datum.lon_deg,
            "datum_alt": track.datum.alt_m,
        },
    }
    if len(coords) == 1:  # a LineString needs two positions
        line["geometry"] = {"type": "Point", "coordinates": coords[0]}
    points = [
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": c},
            "properties": {
                "name": track.name,
                "kind": "pose",
                "index": i,
                **{k: v for k, v in r.items() if k not in ("lat", "lon", "alt")},
            },
        }
        for i, (c, r) in enumerate(zip(coords, rows, strict=True))
    ]
    lon, lat = track.lon_deg, track.lat_deg
    bbox = [float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())]
    return {
        "type": "FeatureCollection",
        "bbox": [round(v, 9) for v in bbox],
        "features": [line, *points],
    }


def _text(parent: ET.Element, tag: str, text: str | None = None, **attrib) -> ET.Element:
    el = ET.SubElement(parent, tag, attrib)
    if text is not None:
        el.text = text
    return el


def _fmt(key: str, v) -> str:
    """A text cell: empty where unknown; ``t`` with the TUM file's 9 decimals, so that it
    matches the TUM and covariance rows' text."""
    if v is None:
        return ""
    return f"{v:.9f}" if key == "t" else str(v)


def _xml(root: ET.Element) -> bytes:
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def to_kml(track: GeoTrack) -> bytes:
    """KML 2.2: a Placemark with the track's LineString (clamped to the ground, so the
    altitude is left out), then a Folder of one Point Placemark per pose, named by its index,
    with a TimeStamp (absolute times only) and the pose's fields as ExtendedData."""
    rows = track.rows
    root = ET.Element("kml", xmlns=KML_NS)
    doc = _text(root, "Document")
    _text(doc, "name", track.name)
    line_style = _text(_text(doc, "Style", id="track"), "LineStyle")
    _text(line_style, "color", "ff2827d6")  # aabbggrr: the page's red
    _text(line_style, "width", "3")
    # A typed Schema: GDAL's LIBKML driver (QGIS's KML reader) and Google Earth read
    # SchemaData as attribute fields, untyped Data elements not always.
    schema = _text(doc, "Schema", name="pose", id="pose")
    for key in _POSE_FIELDS:
        _text(schema, "SimpleField", name=key, type="double")
    pm = _text(doc, "Placemark")
    _text(pm, "name", track.name)
    if track.absolute_time:
        span = _text(pm, "TimeSpan")
        _text(span, "begin", rows[0]["time"])
        _text(span, "end", rows[-1]["time"])
    _text(pm, "styleUrl", "#track")
    coords = [f"{r['lon']},{r['lat']}" for r in rows]
    if len(coords) > 1:
        geom = _text(pm, "LineString")
        _text(geom, "tessellate", "1")
    else:
        geom = _text(pm, "Point")
    _text(geom, "coordinates", " ".join(coords))
    folder = _text(doc, "Folder")
    _text(folder, "name", "poses")
    for i, (r, c) in enumerate(zip(rows, coords, strict=True)):
        p = _text(folder, "Placemark")
        _text(p, "name", str(i))
        if r["time"] is not None:
            _text(_text(p, "TimeStamp"), "when", r["time"])
        data = _text(_text(p, "ExtendedData"), "SchemaData", schemaUrl="#pose")
        for key in _POSE_FIELDS:
            if r[key] is not None:
                _text(data, "SimpleData", _fmt(key, r[key]), name=key)
        _text(_text(p, "Point"), "coordinates", c)
    return _xml(root)


def to_gpx(track: GeoTrack) -> bytes:
    """GPX 1.1: one ``trk`` with one ``trkseg`` of a ``trkpt`` per pose, with ``time``
    (absolute times only) and the other fields in ``extensions``. No ``ele``: GPX's
    elevation is above mean sea level, which needs a geoid model the trajectory lacks."""
    root = ET.Element(
        "gpx",
        {"version": "1.1", "creator": "satfuse", "xmlns": GPX_NS, "xmlns:ogr": GPX_EXT_NS},
    )
    trk = _text(root, "trk")
    _text(trk, "name", track.name)
    seg = _text(trk, "trkseg")
    for r in track.rows:
        pt = _text(seg, "trkpt", lat=str(r["lat"]), lon=str(r["lon"]))
        if r["time"] is not None:
            _text(pt, "time", r["time"])
        ext = _text(pt, "extensions")
        for key in _POSE_FIELDS:
            if r[key] is not None:
                _text(ext, f"ogr:{key}", _fmt(key, r[key]))
    return _xml(root)


def to_csv(track: GeoTrack) -> str:
    """:data:`CSV_HEADER` columns, one row per pose; an unknown value is an empty cell."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_HEADER)
    for r in track.rows:
        w.writerow([_fmt(k, r[k]) for k in CSV_HEADER])
    return buf.getvalue()


def _encode(track: GeoTrack, fmt: str) -> bytes:
    if fmt == "geojson":
        return (json.dumps(to_geojson(track), allow_nan=False) + "\n").encode()
    if fmt == "kml":
        return to_kml(track)
    if fmt == "gpx":
        return to_gpx(track)
    return to_csv(track).encode()


def output_paths(tum_path: Path, formats: Iterable[str], out: Path | None) -> list[Path]:
    """Where each format goes: beside the TUM file (``NAME.geojson``, ``NAME.kml``,
    ``NAME.gpx``, ``NAME.wgs84.csv``) without ``out``;
    ``out`` itself for one format (inside it where it is a folder); inside ``out`` (a
    folder) for several."""
    formats = list(formats)
    tum_path = Path(tum_path)
    if out is None:
        folder = tum_path.parent
    elif len(formats) == 1 and not Path(out).is_dir():
        return [Path(out)]
    else:
        folder = Path(out)
        if folder.exists() and not folder.is_dir():
            raise InputError(folder, "--out must be a folder when several formats are asked")
    return [folder / f"{tum_path.stem}{SUFFIXES[f]}" for f in formats]


def write_track(track: GeoTrack, formats: Iterable[str], paths: Iterable[Path]) -> list[Path]:
    """Write ``track`` in each format to its path, each file atomically, after every
    format is encoded (so an encoding error leaves none written)."""
    encoded = [(path, _encode(track, fmt)) for fmt, path in zip(formats, paths, strict=True)]
    for path, data in encoded:
        with atomic_write(path, "wb") as f:
            f.write(data)
    return [path for path, _ in encoded]


def drive_datum_of(drive: str | Path, sidecars: str | Path | None = None) -> Datum:
    """The datum of a drive folder (first OXTS fix, else first fix of its gps.csv), the one
    ``smooth``, ``track`` and ``compare`` use; InputError where it has neither."""
    from sequences.inspect_drive import drive_datum
    from sequences.kitti_raw import open_drive

    d = open_drive(drive)
    datum = drive_datum(d, Path(sidecars) if sidecars is not None else d.path)
    if datum is None:
        raise InputError(drive, "the drive has no datum: no ground truth (oxts) and no gps.csv")
    return datum


def export_trajectory(
    tum_path: str | Path,
    formats: Iterable[str],
    out: str | Path | None = None,
    datum: Datum | None = None,
    datum_from: str = "the drive",
    leaflet: str | Path | None = None,
) -> tuple[GeoTrack, list[Path]]:
    """Export one TUM trajectory in each of ``formats``; see :func:`output_paths` for where.
    With ``leaflet`` (a folder holding Leaflet's ``leaflet.js``) an HTML page that draws the
    GeoJSON is written too (:func:`leaflet_page`). Returns the track and the paths written."""
    formats = list(parse_formats(",".join(formats)))
    tum = Path(tum_path)
    track = load_track(tum, datum, datum_from)
    paths = output_paths(tum, formats, Path(out) if out is not None else None)
    html = None
    if leaflet is not None:
        base = next((p for f, p in zip(formats, paths, strict=True) if f == "geojson"), None)
        if base is None:
            raise ConfigError("--html draws the GeoJSON: add geojson to --format")
        html = (base.with_suffix(".html"), leaflet_page(to_geojson(track), leaflet))
    written = write_track(track, formats, paths)
    if html is not None:
        with atomic_write(html[0]) as f:
            f.write(html[1])
        written.append(html[0])
    return track, written


def export_folder(folder: str | Path, formats: Iterable[str]) -> list[Path]:
    """Export every ``*.tum`` of ``folder`` (a ``compare`` output: each method's trajectory
    and the ground truth) beside itself, in each of ``formats``. Each TUM file carries its
    datum line."""
    folder = Path(folder)
    formats = list(parse_formats(",".join(formats)))
    tums = sorted(folder.glob("*.tum"))
    if not tums:
        raise InputError(folder, "no *.tum trajectory files to export")
    written = []
    for tum in tums:
        written += write_track(load_track(tum), formats, output_paths(tum, formats, None))
    return written


def find_leaflet(path: str | Path) -> Path:
    """The folder holding ``leaflet.js`` and ``leaflet.css``: ``path`` itself, its ``dist/``
    (the npm package) or ``node_modules/leaflet/dist`` under it (an ``npm install leaflet``
    folder); InputError where none has them."""
    path = Path(path)
    for cand in (path, path / "dist", path / "node_modules" / "leaflet" / "dist"):
        if (cand / "leaflet.js").is_file() and (cand / "leaflet.css").is_file():
            return cand.resolve()
    raise InputError(
        path, "no leaflet.js and leaflet.css here (an `npm install leaflet` folder, or its dist/)"
    )


#: The page :func:`leaflet_page` writes: no tile layer (nothing is fetched from the network),
#: the track in red, the poses in blue and their 95 % ellipses in orange, drawn as polygons
#: with a local spherical approximation (error far below a pixel at street zoom).
_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>__TITLE__</title>
<link rel="stylesheet" href="__LEAFLET__/leaflet.css">
<script src="__LEAFLET__/leaflet.js"></script>
<style>
html, body, #map { height: 100%; margin: 0; }
#map { background: #f4f4f0; }
#title { position: absolute; top: 8px; left: 50px; z-index: 1000; font: 14px sans-serif;
         background: rgba(255,255,255,0.8); padding: 2px 6px; }
</style>
</head>
<body>
<div id="map"></div>
<div id="title">__TITLE__</div>
<script>
const data = __DATA__;
const map = L.map("map", {preferCanvas: true, zoomSnap: 0.25});
L.control.scale({imperial: false}).addTo(map);
const R = 6378137.0;
function ellipse(lat, lon, a, b, azDeg) {
  const az = azDeg * Math.PI / 180, out = [];
  for (let k = 0; k < 36; k++) {
    const s = 2 * Math.PI * k / 36;
    const e = a * Math.cos(s) * Math.sin(az) + b * Math.sin(s) * Math.cos(az);
    const n = a * Math.cos(s) * Math.cos(az) - b * Math.sin(s) * Math.sin(az);
    out.push([lat + n / R * 180 / Math.PI,
              lon + e / (R * Math.cos(lat * Math.PI / 180)) * 180 / Math.PI]);
  }
  return out;
}
const ellipses = L.featureGroup().addTo(map);
for (const f of data.features) {
  const p = f.properties, c = f.geometry.coordinates;
  if (p.kind === "pose" && p.ellipse95_major_m !== null) {
    L.polygon(ellipse(c[1], c[0], p.ellipse95_major_m, p.ellipse95_minor_m,
                      p.ellipse95_azimuth_deg),
              {color: "#ff7f0e", weight: 1, fillOpacity: 0.05}).addTo(ellipses);
  }
}
// L.geoJSON's style applies to the pose markers too: give each kind its own.
const layer = L.geoJSON(data, {
  style: f => f.properties.kind === "pose"
    ? {color: "#1f77b4", weight: 1, fillOpacity: 0.9}
    : {color: "#d62728", weight: 3},
  pointToLayer: (f, ll) => L.circleMarker(ll, {radius: 2.5}),
  onEachFeature: (f, l) => {
    if (f.properties.kind === "pose") {
      l.bindTooltip(`#${f.properties.index} ${f.properties.time || f.properties.t}`);
    }
  },
}).addTo(map);
const bounds = layer.getBounds();
if (ellipses.getLayers().length) bounds.extend(ellipses.getBounds());
map.fitBounds(bounds, {padding: [20, 20]});
document.title += " (drawn)";
</script>
</body>
</html>
"""


def leaflet_page(geojson: dict, leaflet: str | Path) -> str:
    """An HTML page that draws ``geojson`` (embedded) with Leaflet loaded from the local
    folder ``leaflet`` (:func:`find_leaflet`), so it opens without a network."""
    data = json.dumps(geojson, allow_nan=False).replace("</", "<\\/")
    name = geojson["features"][0]["properties"]["name"] if geojson["features"] else "track"
    title = name.replace("&", "&amp;").replace("<", "&lt;")
    return (
        _PAGE.replace("__LEAFLET__", find_leaflet(leaflet).as_uri())
        .replace("__TITLE__", title)
        .replace("__DATA__", data)
    )
