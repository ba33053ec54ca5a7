"""Satellite sources: the mosaic and KITTI tiles unchanged, GeoTIFF orthophotos in any CRS
and XYZ web-map tile folders placed where rasterio and pyproj place them, the patches of
the two map kinds agreeing, and every bad map reported in one line."""

from __future__ import annotations

import types
import warnings
from pathlib import Path

import cv2
import numpy as np
import pymap3d
import pytest

rasterio = pytest.importorskip("rasterio")
from rasterio.transform import from_bounds, from_origin  # noqa: E402
from rasterio.warp import Resampling, reproject  # noqa: E402
from rasterio.warp import transform as rio_transform  # noqa: E402

from sequences import satsource  # noqa: E402
from sequences.errors import InputError  # noqa: E402
from sequences.frames import Datum  # noqa: E402
from sequences.patches import body_to_patch_px, cut_patch, patch_inside, pyramid_level  # noqa: E402
from sequences.satmap import GeoRef, highlyaccurate_m_per_px, write_georef  # noqa: E402
from sequences.satsource import (  # noqa: E402
    OUTSIDE,
    GeoTiffSource,
    MosaicSource,
    TileSource,
    XyzTileSource,
    compass_to_yaw_rad,
    open_map,
)

ORTHO = {
    "zurich": ("orthophotos/zurich_swissimage_0.5m.tif", 0.5),
    "colorado": ("orthophotos/colorado_usgs_hro_0.15m.tif", 0.15),
}
WEB_MERCATOR_HALF_M = 20037508.342789244


def _texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A sharp random texture of 4 px blocks (uint8 RGB): any misplacement shows."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (h // 4 + 1, w // 4 + 1, 3), dtype=np.uint8)
    return np.repeat(np.repeat(small, 4, 0), 4, 1)[:h, :w].copy()


def _write_tif(path: Path, img: np.ndarray, crs=None, transform=None, **kw) -> Path:
    profile = dict(driver="GTiff", width=img.shape[1], height=img.shape[0], dtype=img.dtype)
    profile.update(count=img.shape[2], **kw)
    if crs is not None:
        profile.update(crs=crs, transform=transform)
    with warnings.catch_warnings():  # the files without a georeference are meant so
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(path, "w", **profile) as ds:
            ds.write(img.transpose(2, 0, 1))
    return path


def _utm_tif(path: Path, img: np.ndarray, **kw) -> Path:
    """``img`` as a GeoTIFF in UTM 32N at 0.5 m/px (about 47.85 N, 9.0 E)."""
    tr = from_origin(500000, 5300000, 0.5, 0.5)
    return _write_tif(path, img, crs="EPSG:32632", transform=tr, **kw)


def _reference_patch(tif: Path, T, datum: Datum, size_px: int, m_per_px: float) -> np.ndarray:
    """The patch as rasterio places it: every patch pixel ENU -> WGS84 (pymap3d) -> the
    file's CRS (rasterio.warp.transform) -> pixel (the dataset's inverse transform), then
    bilinear from the whole file."""
    with rasterio.open(tif) as ds:
        img = ds.read([1, 2, 3]).transpose(1, 2, 0)
        inv, crs = ~ds.transform, ds.crs
    c = (size_px - 1) / 2
    u, v = np.meshgrid(np.arange(size_px, dtype=float), np.arange(size_px, dtype=float))
    f, l = (c - v) * m_per_px, (c - u) * m_per_px
    e = T[0] + np.cos(T[2]) * f - np.sin(T[2]) * l
    n = T[1] + np.sin(T[2]) * f + np.cos(T[2]) * l
    lat, lon, _ = pymap3d.enu2geodetic(e, n, 0 * e, datum.lat_deg, datum.lon_deg, datum.alt_m)
    x, y = rio_transform("EPSG:4326", crs, lon.ravel().tolist(), lat.ravel().tolist())
    a, b, c0, d, e2, f0 = inv[:6]
    x, y = np.asarray(x), np.asarray(y)
    col, row = a * x + b * y + c0, d * x + e2 * y + f0
    mx = (col - 0.5).reshape(size_px, size_px).astype(np.float32)
    my = (row - 0.5).reshape(size_px, size_px).astype(np.float32)
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR)


def _tile_bounds_3857(z: int, x: int, y: int) -> tuple[float, float, float, float]:
    step = 2 * WEB_MERCATOR_HALF_M / 2**z
    west = -WEB_MERCATOR_HALF_M + x * step
    north = WEB_MERCATOR_HALF_M - y * step
    return west, north - step, west + step, north


def write_xyz_tiles(tif: Path, root: Path, zoom: int, tile_px: int = 256) -> int:
    """XYZ tiles of a GeoTIFF at ``zoom`` (rasterio reprojection, bilinear; alpha 0 off the
    image), as a tile downloader would lay them out. Returns the number of tiles."""
    with rasterio.open(tif) as src:
        img = src.read([1, 2, 3])
        west, south, east, north = rasterio.warp.transform_bounds(src.crs, "EPSG:4326", *src.bounds)
        s_crs, s_tr = src.crs, src.transform
    n = 2**zoom

    def tile_xy(lon, lat):
        x = (lon + 180) / 360 * n
        y = (1 - np.arcsinh(np.tan(np.radians(lat))) / np.pi) / 2 * n
        return int(np.floor(x)), int(np.floor(y))

    x0, y0 = tile_xy(west, north)
    x1, y1 = tile_xy(east, south)
    count = 0
    for tx in range(x0, x1 + 1):
        for ty in range(y0, y1 + 1):
            dst_tr = from_bounds(*_tile_bounds_3857(zoom, tx, ty), tile_px, tile_px)
            out = np.zeros((4, tile_px, tile_px), np.uint8)
            reproject(
                np.concatenate([img, np.full_like(img[:1], 255)]),
                out,
                src_transform=s_tr,
                src_crs=s_crs,
                dst_transform=dst_tr,
                dst_crs="EPSG:3857",
                resampling=Resampling.bilinear,
            )
            out[3] = np.where(out[3] == 255, 255, 0)
            path = root / str(zoom) / str(tx) / f"{ty}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), cv2.cvtColor(out.transpose(1, 2, 0), cv2.COLOR_RGBA2BGRA))
            count += 1
    return count


def _phase_shift_px(a: np.ndarray, b: np.ndarray) -> float:
    ga = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY).astype(np.float64)
    gb = cv2.cvtColor(b, cv2.COLOR_RGB2GRAY).astype(np.float64)
    (dx, dy), _ = cv2.phaseCorrelate(ga, gb, cv2.createHanningWindow(ga.shape[::-1], cv2.CV_64F))
    return float(np.hypot(dx, dy))


# ----------------------------------------------------------------------------- mosaic, tiles


def test_mosaic_and_kitti_tile_patches_unchanged(tmp_path):
    """The moved sources cut the very patches the front end cut before (same functions,
    same frames): bit-identical, and declined where patch_inside says so."""
    datum = Datum(48.0, 11.0, 500.0)
    img = _texture(600, 500, seed=1)
    geo = GeoRef(datum, -50.0, 60.0, 0.2, 500, 600)
    (tmp_path / "satellite").mkdir()
    cv2.imwrite(str(tmp_path / "satellite" / "mosaic.png"), img[..., ::-1])
    write_georef(tmp_path / "satellite" / "mosaic.json", geo)
    src = MosaicSource(tmp_path / "satellite", 0.5)
    world = Datum(48.0003, 11.0002, 480.0)  # the drive's datum differs from the mosaic's
    for T in ([10.0, -20.0, 0.3], [-5.0, 3.0, -2.0], [40.0, 0.0, 1.0]):
        p = src.patch(0, np.array(T), world, 96, 0.5)
        T_g = satsource.poses_between_datums(np.array(T), world, datum)
        lvl, g = pyramid_level(img, geo, 0.5)
        if not patch_inside(g, T_g, 96, 0.5):
            assert p == OUTSIDE
            continue
        assert p.datum == datum and np.array_equal(p.T_prior, T_g)
        assert np.array_equal(p.image, cut_patch(lvl, g, T_g, 96, 0.5))
    assert src.patch(0, np.array([40.0, 0.0, 1.0]), world, 96, 0.5) == OUTSIDE

    tiles = tmp_path / "tiles"
    tiles.mkdir()
    tile = _texture(512, 512, seed=2)
    cv2.imwrite(str(tiles / f"{3:010d}.png"), tile[..., ::-1])
    oxts = np.zeros((5, 30))
    oxts[3, :3] = (49.01, 8.43, 110.0)
    drive = types.SimpleNamespace(path=tmp_path, oxts=types.SimpleNamespace(values=oxts))
    ts = TileSource(tiles, drive)
    fix = Datum(49.01, 8.43, 110.0)
    p = ts.patch(3, np.array([1.0, 2.0, 0.4]), fix, 128, 0.3)
    mpp = highlyaccurate_m_per_px()
    g = GeoRef(fix, -(511) / 2 * mpp, 511 / 2 * mpp, mpp, 512, 512)
    assert np.array_equal(p.image, cut_patch(tile, g, np.array([1.0, 2.0, 0.4]), 128, 0.3))
    with pytest.raises(InputError, match="missing or unreadable"):
        ts.patch(2, np.zeros(3), fix, 128, 0.3)


def test_front_end_still_exports_the_sources():
    from fusion import frontend

    assert frontend.MosaicSource is MosaicSource and frontend.TileSource is TileSource
    assert frontend.satellite_source is satsource.satellite_source


# ----------------------------------------------------------------------------- real orthophotos


@pytest.mark.realdata
@pytest.mark.parametrize("name", sorted(ORTHO))
def test_geotiff_pixels_where_rasterio_puts_them(shared_data, name):
    """WGS84 points land on the pixel rasterio's transform (with pyproj) gives, and a
    patch equals the one resampled from rasterio's own per-pixel mapping."""
    rel, native = ORTHO[name]
    tif = shared_data / rel
    src = GeoTiffSource(tif)
    info = src.info()
    assert info.m_per_px == pytest.approx((native, native), rel=2e-3)
    w, s, e, n = info.bounds_deg
    rng = np.random.default_rng(0)
    lon = rng.uniform(w, e, 50)
    lat = rng.uniform(s, n, 50)
    with rasterio.open(tif) as ds:
        x, y = rio_transform("EPSG:4326", ds.crs, lon.tolist(), lat.tolist())
        rows, cols = rasterio.transform.rowcol(ds.transform, x, y, op=float)
    col, row = src.lonlat_to_px(lon, lat)
    # rowcol gives corner coordinates; ours count pixel centres from 0
    assert np.abs(col + 0.5 - np.asarray(cols)).max() < 0.5
    assert np.abs(row + 0.5 - np.asarray(rows)).max() < 0.5
    assert np.abs(col + 0.5 - np.asarray(cols)).max() < 1e-6  # in fact exact

    lat_c, lon_c = info.centre_deg
    datum = Datum(lat_c, lon_c)
    m = 1.5 * native  # coarser than the file, not yet decimated (that is tested below)
    S = 64 if name == "colorado" else 160
    T = np.array([1.5, -2.0, np.radians(25.0)])
    A, resid = src.patch_affine(T, datum, S, m)
    assert resid < 1e-4  # the affine fit is exact to far below a pixel
    for m_out in (native, m):
        p = src.patch(0, T, datum, S, m_out)
        assert not isinstance(p, str)
        ref = _reference_patch(tif, T, datum, S, m_out)
        assert _phase_shift_px(p.image, ref) < 0.01
        assert np.abs(p.image.astype(float) - ref).mean() < 0.05

    # A prior outside the map is declined.
    assert src.patch(0, np.array([5000.0, 0.0, 0.0]), datum, S, m) == OUTSIDE


@pytest.mark.realdata
@pytest.mark.parametrize(
    "name,zoom,m_fine,m_coarse", [("zurich", 18, 0.7, 1.0), ("colorado", 20, 0.2, 0.3)]
)
def test_geotiff_and_its_xyz_tiles_give_the_same_patch(
    shared_data, tmp_path, name, zoom, m_fine, m_coarse
):
    """Tiles made of the orthophoto (rasterio's reprojection to Web Mercator) give the
    patch the orthophoto gives. Alignment is measured where neither side decimates
    (``m_fine``): within 0.05 px. Content: the tiles resample the photo once more
    (bilinear, at about 0.8 of its pixel) and, at ``m_coarse``, each side decimates by its
    own whole factor, so sharp urban edges differ by a few grey levels (measured 2 to 3)."""
    tif = shared_data / ORTHO[name][0]
    assert write_xyz_tiles(tif, tmp_path / "xyz", zoom) >= 2
    geo_src = open_map(tif)
    xyz = open_map(tmp_path / "xyz")
    assert isinstance(xyz, XyzTileSource) and xyz.zoom == zoom
    gi, xi = geo_src.info(), xyz.info()
    assert xi.bounds_deg[0] <= gi.bounds_deg[0] and xi.bounds_deg[2] >= gi.bounds_deg[2]
    lat_c, lon_c = gi.centre_deg
    datum = Datum(lat_c, lon_c)
    S = 64 if name == "colorado" else 128
    for yaw_deg in (0.0, 37.0):
        T = np.array([0.7, -1.1, np.radians(yaw_deg)])
        for m, shift_px in ((m_fine, 0.05), (m_coarse, None)):
            a = geo_src.patch(0, T, datum, S, m)
            b = xyz.patch(0, T, datum, S, m)
            assert not isinstance(a, str) and not isinstance(b, str), (a, b)
            if shift_px is not None:
                assert _phase_shift_px(a.image, b.image) < shift_px
            diff = np.abs(a.image.astype(float) - b.image)
            assert diff.mean() < 5.0, diff.mean()
    # The tiles' edge (alpha 0 off the photo) is nodata: a patch reaching it is declined.
    w, s, e, n = gi.bounds_deg
    edge = pymap3d.geodetic2enu(lat_c, e, 0, lat_c, lon_c, 0)[0]
    at_edge = xyz.patch(0, np.array([edge, 0.0, 0.0]), datum, S, m_coarse)
    assert at_edge.startswith(OUTSIDE) or at_edge == "patch touches the map's nodata"


# ----------------------------------------------------------------------------- synthetic files


def test_geographic_crs_geotiff(tmp_path):
    """An EPSG:4326 file (degrees per pixel) at 60 N: bounds, ground resolution, pixels and
    patch content as rasterio places them."""
    img = _texture(400, 500, seed=3)
    d_lon, d_lat = 2e-5, 1e-5  # about 1.11 m x 1.11 m at 60 N
    tr = from_origin(10.0, 60.002, d_lon, d_lat)
    tif = _write_tif(tmp_path / "geo.tif", img, crs="EPSG:4326", transform=tr)
    src = GeoTiffSource(tif)
    info = src.info()
    assert info.bounds_deg == pytest.approx(
        (10.0, 60.002 - 400 * d_lat, 10.0 + 500 * d_lon, 60.002)
    )
    assert "geographic" in info.crs
    lat_mid = 60.002 - 200 * d_lat
    ex = d_lon * np.pi / 180 * 6378137 * np.cos(np.radians(lat_mid))
    assert info.m_per_px[0] == pytest.approx(ex, rel=5e-3)
    col, row = src.lonlat_to_px(np.array([10.0 + 123.5 * d_lon]), np.array([60.002 - 77.5 * d_lat]))
    assert col[0] == pytest.approx(123.0, abs=1e-6) and row[0] == pytest.approx(77.0, abs=1e-6)
    lat_c, lon_c = info.centre_deg
    datum = Datum(lat_c, lon_c)
    T = np.array([3.0, -4.0, np.radians(-70.0)])
    p = src.patch(0, T, datum, 96, 1.2)
    ref = _reference_patch(tif, T, datum, 96, 1.2)
    assert _phase_shift_px(p.image, ref) < 0.1
    assert np.abs(p.image.astype(float) - ref).mean() < 1.0


def test_decimated_reads_keep_positions(tmp_path):
    """Where the file is much finer than asked, the window is read decimated (GDAL
    average) and its pixels still lie where they belong: a disc's centroid lands on the
    patch pixel the geometry puts it, within 0.1 px, from the GeoTIFF and from its tiles."""
    img = np.zeros((800, 800, 3), np.uint8)
    cx, cy = 431.3, 377.8  # disc centre, file pixel (centres at integers)
    yy, xx = np.mgrid[0:800, 0:800]
    img[(xx - cx) ** 2 + (yy - cy) ** 2 < 40**2] = 255
    tr = from_origin(500000, 5300000, 0.1, 0.1)
    src = GeoTiffSource(_write_tif(tmp_path / "disc.tif", img, crs="EPSG:32632", transform=tr))
    lat, lon = src.info().centre_deg
    (lon_d,), (lat_d,) = rio_transform(
        "EPSG:32632", "EPSG:4326", [500000 + (cx + 0.5) * 0.1], [5300000 - (cy + 0.5) * 0.1]
    )
    e, n, _ = pymap3d.geodetic2enu(lat_d, lon_d, 0, lat, lon, 0)
    write_xyz_tiles(src.path, tmp_path / "xyz", 20)  # 0.1 m/px at 47.85 N
    xyz = open_map(tmp_path / "xyz")
    S = 64
    vv, uu = np.mgrid[0:S, 0:S]
    for m, yaw in ((0.25, 0.0), (0.5, 0.6), (0.5, 0.0)):  # 2.5 and 5 map px per patch px
        T = np.array([e - 3.0, n + 2.0, yaw])
        de, dn = e - T[0], n - T[1]
        f, l = np.cos(yaw) * de + np.sin(yaw) * dn, -np.sin(yaw) * de + np.cos(yaw) * dn
        want = body_to_patch_px(f, l, S, m)
        for source in (src, xyz):
            w = source.patch(0, T, Datum(lat, lon), S, m).image[..., 0].astype(float)
            got = ((w * uu).sum() / w.sum(), (w * vv).sum() / w.sum())
            assert np.abs(np.subtract(got, want)).max() < 0.1, (source, m, got, want)


def test_rotated_geotransform(tmp_path):
    """A geotransform with rotation terms (a map not north-up) is placed as rasterio does."""
    tr = rasterio.Affine(0.4, 0.12, 500000.0, 0.12, -0.4, 5300000.0)
    tif = _write_tif(
        tmp_path / "rot.tif", _texture(300, 300, seed=9), crs="EPSG:32632", transform=tr
    )
    src = GeoTiffSource(tif)
    lat, lon = src.info().centre_deg
    T, datum = np.array([1.0, 2.0, 0.3]), Datum(lat, lon)
    p = src.patch(0, T, datum, 64, 0.5)
    ref = _reference_patch(tif, T, datum, 64, 0.5)
    assert _phase_shift_px(p.image, ref) < 0.02
    assert np.abs(p.image.astype(float) - ref).mean() < 0.5


def test_exact_fallback_matches_the_affine(tmp_path, monkeypatch):
    """The per-pixel mapping (used where the affine fit would miss) cuts the same patch."""
    img = _texture(300, 300, seed=4)
    tif = _utm_tif(tmp_path / "utm.tif", img)
    src = GeoTiffSource(tif)
    lat, lon = src.info().centre_deg
    T, datum = np.array([2.0, 1.0, 0.8]), Datum(lat, lon)
    a = src.patch(0, T, datum, 100, 0.6).image
    monkeypatch.setattr(satsource, "AFFINE_TOLERANCE_PX", -1.0)
    b = src.patch(0, T, datum, 100, 0.6).image
    assert np.abs(a.astype(int) - b).max() <= 2


def test_heading_turns_the_patch(tmp_path):
    """Compass heading 90 (east up) is the north-up patch turned a quarter counter-clockwise."""
    img = _texture(300, 300, seed=5)
    tif = _utm_tif(tmp_path / "utm.tif", img)
    src = GeoTiffSource(tif)
    lat, lon = src.info().centre_deg
    north = src.patch(0, np.array([0, 0, compass_to_yaw_rad(0)]), Datum(lat, lon), 81, 0.5)
    east = src.patch(0, np.array([0, 0, compass_to_yaw_rad(90)]), Datum(lat, lon), 81, 0.5)
    assert np.abs(east.image.astype(int) - np.rot90(north.image)).mean() < 1.0
    assert np.abs(east.image.astype(int) - north.image).mean() > 20


def test_nodata_and_alpha_are_declined(tmp_path):
    img = _texture(200, 200, seed=6)
    img[:, :40] = 0
    tif = _utm_tif(tmp_path / "nd.tif", img, nodata=0)
    src = GeoTiffSource(tif)
    assert "value 0" in src.info().nodata
    lat, lon = src.info().centre_deg
    datum = Datum(lat, lon)
    ok = src.patch(0, np.array([10.0, 0, 0]), datum, 40, 0.5)
    assert not isinstance(ok, str)
    assert src.patch(0, np.array([-22.0, 0, 0]), datum, 40, 0.5) == "patch touches the map's nodata"
    # partial (a refinement's re-cut): no decline, black off the data
    assert not isinstance(src.patch(0, np.array([-22.0, 0, 0]), datum, 40, 0.5, partial=True), str)

    rgba = np.dstack([_texture(200, 200, seed=7), np.full((200, 200), 255, np.uint8)])
    rgba[150:, :, 3] = 0
    tif = _utm_tif(tmp_path / "alpha.tif", rgba, alpha="YES")
    src = GeoTiffSource(tif)
    assert src.patch(0, np.array([0, -30.0, 0]), datum, 40, 0.5) == "patch touches the map's nodata"
    assert not isinstance(src.patch(0, np.array([0, 10.0, 0]), datum, 40, 0.5), str)


def test_bad_maps_one_line_each(tmp_path):
    img = _texture(64, 64)
    cases = {
        _write_tif(tmp_path / "nocrs.tif", img): "no CRS",
        _write_tif(
            tmp_path / "notransform.tif",
            img,
            crs="EPSG:32632",
            transform=rasterio.Affine.identity(),
        ): "no geotransform",
        _utm_tif(tmp_path / "u16.tif", img.astype(np.uint16)): "8-bit",
    }
    (tmp_path / "text.tif").write_text("not an image\n")
    cases[tmp_path / "text.tif"] = "not a raster"
    cases[tmp_path / "absent.tif"] = "does not exist"
    for path, what in cases.items():
        with pytest.raises(InputError, match=what) as err:
            open_map(path)
        assert str(path) in str(err.value) and "\n" not in str(err.value)

    # tile folders
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not an XYZ tile folder"):
        open_map(tmp_path / "empty")
    root = tmp_path / "xyz"
    for z, x, y in ((16, 34000, 22000), (17, 68000, 44000), (17, 68001, 44000)):
        (root / str(z) / str(x)).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / str(z) / str(x) / f"{y}.jpg"), _texture(256, 256))
    with pytest.raises(InputError, match="zooms 16, 17: choose one with --zoom"):
        open_map(root)
    with pytest.raises(InputError, match="no tiles at zoom 18"):
        open_map(root, zoom=18)
    xyz = open_map(root, zoom=17)
    lat, lon = xyz.px_to_latlon(np.array([68000.5 * 256]), np.array([44000.5 * 256]))
    datum = Datum(float(lat[0]), float(lon[0]))
    assert not isinstance(xyz.patch(0, np.zeros(3), datum, 64, 0.5), str)
    # The patch reaches into tile 44001 (absent): declined naming it; far away: outside.
    south = xyz.patch(0, np.array([0.0, -85.0, 0.0]), datum, 64, 0.5)
    assert south == f"{OUTSIDE} (tile 17/68000/44001 missing)"
    assert xyz.patch(0, np.array([1e5, 0, 0]), datum, 64, 0.5).startswith(OUTSIDE)
    with pytest.raises(InputError, match="--zoom is for XYZ tile folders"):
        open_map(tmp_path / "text.tif", zoom=3)


def test_xyz_tile_cache_is_bounded(tmp_path):
    root = tmp_path / "xyz"
    for x in range(4):
        for y in range(4):
            folder = root / "18" / str(136000 + x)
            folder.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(folder / f"{88000 + y}.png"), _texture(256, 256, x + 4 * y))
    xyz = XyzTileSource(root, cache_tiles=3)
    lat, lon = xyz.px_to_latlon(np.array([136002 * 256.0]), np.array([88002 * 256.0]))
    p = xyz.patch(0, np.zeros(3), Datum(float(lat[0]), float(lon[0])), 200, 0.5)
    assert not isinstance(p, str)
    assert len(xyz._cache) == 3  # the patch needed 4 tiles; the oldest left the cache
    assert xyz.info().m_per_px[0] == pytest.approx(
        satsource.web_mercator_m_per_px(xyz.info().centre_deg[0], 18), rel=1e-9
    )


# ----------------------------------------------------------------------------- command line


def test_map_cli_info_and_cut(tmp_path, capsys):
    from fusion.cli import main

    img = _texture(300, 300, seed=8)
    tif = _utm_tif(tmp_path / "utm.tif", img)
    assert main(["map", "info", str(tif)]) == 0
    out = capsys.readouterr().out
    # ground metres: UTM at its central meridian scales by 0.9996
    assert "EPSG:32632" in out and "0.5002 x 0.5002 m/px" in out and "bounds WGS84" in out
    lat, lon = GeoTiffSource(tif).info().centre_deg
    png = tmp_path / "cut.png"
    args = ["map", "cut", str(tif), "--lat", str(lat), "--lon", str(lon), "--size", "64"]
    assert main([*args, "--m-per-px", "0.5", "--heading", "30", "--out", str(png)]) == 0
    cut = cv2.imread(str(png))[..., ::-1]
    assert cut.shape == (64, 64, 3)
    want = GeoTiffSource(tif).patch(0, np.array([0, 0, np.radians(60)]), Datum(lat, lon), 64, 0.5)
    assert np.array_equal(cut, want.image)
    # a patch off the map: one line naming the file, exit 2, nothing written
    bad = tmp_path / "bad.png"
    far = ["map", "cut", str(tif), "--lat", str(lat + 0.01), "--lon", str(lon)]
    assert main([*far, "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(tif) in err and OUTSIDE in err and "map covers" in err
    assert not bad.exists()


# ----------------------------------------------------------------------------- through localize


@pytest.fixture(scope="module")
def drive_and_net(tmp_path_factory):
    """A 12-frame synthetic drive with its mosaic, simulated consumer GPS (``side``) and
    GPS + wheel odometry (``side_track``), a tiny untrained checkpoint, and the mosaic
    written as a GeoTIFF."""
    import shutil

    from flownet.checkpoint import save_checkpoint
    from flownet.config import tiny_config
    from flownet.model import DenseFlowNet
    from sequences.commands import write_sensor_sidecars
    from sequences.satmap import read_georef
    from sequences.satsource import write_georef_geotiff
    from tests.drive_fixtures import small_synthetic_drive

    root = tmp_path_factory.mktemp("maps")
    drive = small_synthetic_drive(root, 300.0, 96, 32, frames=12)
    side_track = write_sensor_sidecars(drive, out=root / "side_track", log=lambda line: None)
    side = root / "side"  # GPS only: with odometry, localize waits for the track's heading
    side.mkdir()
    shutil.copyfile(side_track / "gps.csv", side / "gps.csv")
    cfg = tiny_config()
    ckpt = root / "tiny.pt"
    save_checkpoint(ckpt, cfg, DenseFlowNet(cfg.model))
    sat = drive / "satellite"
    mosaic = cv2.imread(str(sat / "mosaic.png"))[..., ::-1]
    tif = write_georef_geotiff(root / "mosaic.tif", mosaic, read_georef(sat / "mosaic.json"))
    return drive, side, ckpt, tif, cfg, side_track


@pytest.mark.slow
def test_mosaic_as_geotiff_gives_the_mosaic_patches(drive_and_net):
    """The mosaic written as a GeoTIFF (orthographic CRS about its datum) cuts the mosaic's
    patches: aligned within 0.05 px where neither decimates (0.3 m/px from 0.2); at the
    network's 0.8 m/px each decimates with its own filter (a Gaussian pyramid, block
    averages), hence a few grey levels apart."""
    drive, _, _, tif, cfg, _ = drive_and_net
    from sequences.kitti_raw import open_drive

    d = open_drive(drive)
    S = cfg.model.sat_size_px
    geo = open_map(tif)
    for m, shift_px in ((0.3, 0.05), (cfg.model.m_per_px, None)):
        mos = MosaicSource(drive / "satellite", m)
        for T in d.poses_enu()[::4]:
            a, b = mos.patch(0, T, d.datum, S, m), geo.patch(0, T, d.datum, S, m)
            assert isinstance(a, str) == isinstance(b, str)
            if isinstance(a, str):
                continue
            if shift_px is not None:
                assert _phase_shift_px(a.image, b.image) < shift_px
            assert np.abs(a.image.astype(float) - b.image).mean() < 6.0


@pytest.mark.slow
def test_localize_and_track_through_a_geotiff(drive_and_net, tmp_path, capsys):
    """``--satellite MAP`` on localize and track: the same frames localized as through the
    drive's mosaic, and a bad map refused in one line before anything is written."""
    from fusion.cli import main
    from sequences.sidecars import read_crossview_csv

    drive, side, ckpt, tif, _, side_track = drive_and_net
    common = ["--drive", str(drive), "--checkpoint", str(ckpt), "--sidecars", str(side)]
    out_m, out_g = tmp_path / "mosaic.csv", tmp_path / "geotiff.csv"
    assert main(["localize", *common, "--out", str(out_m)]) == 0
    assert main(["localize", *common, "--out", str(out_g), "--satellite", str(tif)]) == 0
    rows_m, rows_g = read_crossview_csv(out_m), read_crossview_csv(out_g)
    assert len(rows_m) == len(rows_g) > 0
    np.testing.assert_array_equal(rows_m.t_s, rows_g.t_s)
    capsys.readouterr()
    bad = tmp_path / "nocrs.tif"
    _write_tif(bad, _texture(32, 32))
    assert (
        main(["localize", *common, "--out", str(tmp_path / "x.csv"), "--satellite", str(bad)]) == 2
    )
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no CRS" in err and not (tmp_path / "x.csv").exists()
    out = tmp_path / "track"
    args = ["track", "--drive", str(drive), "--sidecars", str(side_track), "--out", str(out)]
    assert (
        main([*args, "--frontend", "network", "--checkpoint", str(ckpt), "--satellite", str(tif)])
        == 0
    )
    assert (out / "crossview_network.csv").is_file()
    assert main([*args, "--satellite", str(tif)]) == 2  # the crossview front end cuts no patch
    assert "--frontend network" in capsys.readouterr().err


@pytest.mark.slow
def test_dataset_cuts_its_patches_from_a_given_source(drive_and_net, tmp_path):
    """``CrossViewDataset(satellite=...)``: a KITTI-layout root with no tiles at all serves
    the patches of the map given, where the drive's mosaic has the same ground."""
    import torch

    from sequences.crossview_dataset import CrossViewDataset
    from sequences.highlyaccurate import SplitRow, write_split_file

    drive, _, _, tif, _, _ = drive_and_net
    root = tmp_path / "kitti"
    date = drive.parent.name
    (root / "raw_data").mkdir(parents=True)
    (root / "raw_data" / date).symlink_to(drive.parent)  # the drive and its calibration
    (root / "satmap").mkdir()  # the layout's mark; no tile is read
    rows = [SplitRow(date, drive.name, i, (0.3, -0.2, 0.1)) for i in (0, 5, 11)]
    write_split_file(root / "test1_files.txt", rows)
    kw = dict(ground_size_wh=(96, 32), sat_size_px=96, m_per_px=0.3)
    ds = CrossViewDataset(root, "test1", satellite=open_map(tif), **kw)
    mosaic = MosaicSource(drive / "satellite", 0.3)
    for i, r in enumerate(rows):
        item = ds[i]
        o = ds._drive(r).drive.oxts.values[r.frame]
        fix = Datum(float(o[0]), float(o[1]), float(o[2]))
        want = mosaic.patch(0, item["T_w_prior"].numpy(), fix, 96, 0.3).image
        got = (item["satellite"].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
        assert _phase_shift_px(got, want) < 0.05
        assert np.abs(got.astype(float) - want).mean() < 3.0
        assert torch.equal(ds.satellite_at(i, torch.zeros(3).numpy()), item["satellite"])
    far_map = GeoTiffSource(_utm_tif(tmp_path / "far.tif", _texture(64, 64)))
    far = CrossViewDataset(root, "test1", satellite=far_map, **kw)
    with pytest.raises(InputError, match=f"frame 0: {OUTSIDE}"):
        far[0]
