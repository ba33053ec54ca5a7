"""Satellite sources: where the heading-up query patches around a prior come from.

Every source answers one question, :meth:`SatelliteSource.patch`: the ``size_px`` patch at
``m_per_px`` around a prior ``T_w_prior`` (east m, north m, yaw rad CCW from east, ENU about
a :class:`~sequences.frames.Datum`), with the geometry of :mod:`sequences.patches`, or the
reason it is declined (the patch leaves the map, or touches its nodata).

- :class:`MosaicSource`: a drive's own georeferenced mosaic (``satellite/mosaic.png`` +
  ``mosaic.json``, the synthetic towns), read once.
- :class:`TileSource`: HighlyAccurate's per-frame KITTI tiles
  (``<root>/satmap/<date>/<drive>/<frame>.png``), each centred on the frame's OXTS fix.
- :class:`GeoTiffSource`: an orthophoto in any projected or geographic CRS, read window by
  window with rasterio (never the whole file for a patch).
- :class:`XyzTileSource`: a folder of web-map tiles ``<zoom>/<x>/<y>.png|jpg`` (Web
  Mercator, the layout of tile downloaders and QGIS's "Generate XYZ tiles"), stitched per patch.

Map files (GeoTIFF, XYZ): the patch's pixel grid is carried exactly ENU -> geodetic (pymap3d,
the datum) -> the map's CRS (pyproj) -> map pixel at a 5 x 5 grid of points, and an affine
map fitted to them; over a patch (a few hundred metres) every projection in use is affine
to far below a hundredth of a pixel, and the fit's residual is checked on every patch (a
patch where it is not falls back to the exact per-pixel mapping and ``cv2.remap``). The
affine lets the window be read once, decimated by a whole factor (GDAL's ``average``, from
the file's overviews where it has them) when the map is much finer than asked, and warped
with one ``cv2.warpAffine``, as the mosaic is.
"""

from __future__ import annotations

import math
import os
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .errors import InputError
from .frames import Datum, enu_to_geodetic, geodetic_to_enu, poses_between_datums
from .patches import cut_patch, patch_inside, pyramid_level
from .satmap import GeoRef, highlyaccurate_m_per_px, read_georef, web_mercator_m_per_px

__all__ = [
    "OUTSIDE",
    "GeoTiffSource",
    "MapInfo",
    "MosaicSource",
    "SatellitePatch",
    "SatelliteSource",
    "TileSource",
    "XyzTileSource",
    "compass_to_yaw_rad",
    "cut_map_patch",
    "open_map",
    "satellite_source",
    "write_georef_geotiff",
]

#: The decline reason of a patch that leaves the map (``declined_lines`` groups by it).
OUTSIDE = "patch outside the satellite map"
#: A map file's affine fit may miss the exact mapping by this much (map pixels) before the
#: patch is cut through the exact per-pixel mapping instead.
AFFINE_TOLERANCE_PX = 0.01
#: Read decimated (by a whole factor) where the map is this many times finer than asked:
#: bilinear minifying by 2 or more aliases (``pyramid_level``'s threshold).
DECIMATE_ABOVE = 1.9


@dataclass(frozen=True)
class SatellitePatch:
    """A heading-up patch and the frame its prior is expressed in.

    ``image``: ``(S, S, 3)`` uint8 RGB. ``T_prior``: the prior (east m, north m, yaw rad) in
    ENU about ``datum``, the frame in which the network's result is composed.
    """

    image: np.ndarray
    T_prior: np.ndarray
    datum: Datum


class SatelliteSource:
    """Query patches around a prior: :meth:`patch`."""

    def patch(
        self,
        i: int,
        T_w_prior,
        datum: Datum,
        size_px: int,
        m_per_px: float,
        *,
        partial: bool = False,
    ) -> SatellitePatch | str:  # pragma: no cover - interface
        """Frame ``i``'s heading-up patch around ``T_w_prior`` (ENU about ``datum``), or the
        reason it is declined. ``partial``: black where it leaves the map instead (a
        refinement's re-cut of a patch that was inside)."""
        raise NotImplementedError


# ----------------------------------------------------------------------------- rasters


class RasterSource(SatelliteSource):
    """A source that holds a whole north-up raster per frame: ``raster(i)``."""

    def raster(self, i: int) -> tuple[np.ndarray, GeoRef]:  # pragma: no cover - interface
        raise NotImplementedError

    def patch(self, i, T_w_prior, datum, size_px, m_per_px, *, partial=False):
        img, geo = self.raster(i)
        T_g_prior = poses_between_datums(T_w_prior, datum, geo.datum)
        if not partial and not patch_inside(geo, T_g_prior, size_px, m_per_px):
            return OUTSIDE
        return SatellitePatch(
            cut_patch(img, geo, T_g_prior, size_px, m_per_px), T_g_prior, geo.datum
        )


class MosaicSource(RasterSource):
    """One georeferenced mosaic for the whole drive (read once, pyramid level cached)."""

    def __init__(self, sat_dir: Path, m_per_px: float):
        img = cv2.imread(str(sat_dir / "mosaic.png"), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(sat_dir / "mosaic.png", "cannot read the satellite mosaic")
        geo = read_georef(sat_dir / "mosaic.json")
        self._img, self._geo = pyramid_level(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), geo, m_per_px)

    def raster(self, i: int) -> tuple[np.ndarray, GeoRef]:
        return self._img, self._geo


class TileSource(RasterSource):
    """HighlyAccurate's per-frame KITTI tiles, each centred on the frame's OXTS fix."""

    def __init__(self, tiles_dir: Path, drive):
        if drive.oxts is None:
            raise InputError(drive.path, "HighlyAccurate tiles are centred on OXTS fixes: no oxts/")
        self.tiles_dir = tiles_dir
        self.drive = drive

    def raster(self, i: int) -> tuple[np.ndarray, GeoRef]:
        path = self.tiles_dir / f"{i:010d}.png"
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(path, "satellite tile is missing or unreadable")
        o = self.drive.oxts.values[i]
        mpp = highlyaccurate_m_per_px()
        h, w = img.shape[:2]
        geo = GeoRef(
            Datum(*(float(v) for v in o[:3])), -(w - 1) / 2 * mpp, (h - 1) / 2 * mpp, mpp, w, h
        )
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB), geo


# ----------------------------------------------------------------------------- map files


@dataclass
class MapInfo:
    """What a map file covers (``satfuse map info``)."""

    path: Path
    kind: str
    crs: str
    size_px: tuple[int, int]  # (width, height) of the map (of its tiles' extent for XYZ)
    m_per_px: tuple[float, float]  # ground metres per pixel (east-west, north-south) at the centre
    bounds_deg: tuple[
        float, float, float, float
    ]  # WGS84 (west lon, south lat, east lon, north lat)
    bands: str
    nodata: str
    extra: dict = field(default_factory=dict)

    @property
    def centre_deg(self) -> tuple[float, float]:
        """(lat, lon) of the bounds' centre."""
        w, s, e, n = self.bounds_deg
        return (s + n) / 2, (w + e) / 2

    def lines(self) -> list[str]:
        w, s, e, n = self.bounds_deg
        lat, lon = self.centre_deg
        out = [
            f"map          {self.path}",
            f"kind         {self.kind}",
            f"crs          {self.crs}",
            f"size         {self.size_px[0]} x {self.size_px[1]} px, {self.bands}",
            f"resolution   {self.m_per_px[0]:.4f} x {self.m_per_px[1]:.4f} m/px "
            "(ground, east-west x north-south, at the centre)",
            f"bounds WGS84 lon {w:.7f} .. {e:.7f}, lat {s:.7f} .. {n:.7f}",
            f"centre       lat {lat:.7f}, lon {lon:.7f}",
            f"extent       {self.size_px[0] * self.m_per_px[0]:.1f} m x "
            f"{self.size_px[1] * self.m_per_px[1]:.1f} m",
            f"nodata       {self.nodata}",
        ]
        out += [f"{k:12s} {v}" for k, v in self.extra.items()]
        return out


class MapFileSource(SatelliteSource):
    """A map in pixel coordinates of its own (``col``, ``row``; pixel centres at integers):
    the patch geometry, the affine fit, the window read and the decline reasons.

    Subclasses give ``path``, ``width_px``, ``height_px``, :meth:`lonlat_to_px` and
    :meth:`read_window`."""

    path: Path
    width_px: int
    height_px: int

    def lonlat_to_px(self, lon_deg, lat_deg) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        """WGS84 longitude/latitude -> map pixel (col, row), pixel centres at integers."""
        raise NotImplementedError

    def read_window(
        self, col0: int, row0: int, col1: int, row1: int, out_wh: tuple[int, int]
    ) -> tuple[np.ndarray, np.ndarray | None, str | None]:  # pragma: no cover
        """Map pixels ``[col0, col1) x [row0, row1)`` (inside the map) resampled to
        ``out_wh``: ``(H, W, 3)`` uint8 RGB, a validity mask (uint8, 255 valid; None when
        all is valid) and, where part of the window has no data at all (a missing tile),
        the reason, else None."""
        raise NotImplementedError

    # -- geometry

    def patch_to_px(
        self, T_w_prior, datum: Datum, size_px: int, m_per_px: float, uv: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact map pixel (col, row) of patch pixels ``uv`` (``(N, 2)``)."""
        x0, y0, psi = (float(t) for t in T_w_prior)
        c, s = math.cos(psi), math.sin(psi)
        h = (size_px - 1) / 2 * m_per_px
        f = h - m_per_px * uv[:, 1]
        l = h - m_per_px * uv[:, 0]
        east = x0 + c * f - s * l
        north = y0 + s * f + c * l
        lla = enu_to_geodetic(east, north, np.zeros_like(east), datum)
        return self.lonlat_to_px(lla[:, 1], lla[:, 0])

    def patch_affine(
        self, T_w_prior, datum: Datum, size_px: int, m_per_px: float
    ) -> tuple[np.ndarray, float]:
        """The 2x3 affine map from patch pixels (u, v) to map pixels, fitted to the exact
        mapping at 5 x 5 points across the patch, and its largest residual (map px)."""
        t = np.linspace(0.0, size_px - 1.0, 5)
        uv = np.stack(np.meshgrid(t, t), -1).reshape(-1, 2)
        col, row = self.patch_to_px(T_w_prior, datum, size_px, m_per_px, uv)
        X = np.column_stack([uv, np.ones(len(uv))])
        A, *_ = np.linalg.lstsq(X, np.column_stack([col, row]), rcond=None)
        resid = X @ A - np.column_stack([col, row])
        return A.T, float(np.abs(resid).max())

    def patch(self, i, T_w_prior, datum, size_px, m_per_px, *, partial=False):
        S = int(size_px)
        A, resid_px = self.patch_affine(T_w_prior, datum, S, m_per_px)
        corners = np.array([[0, 0, 1], [S - 1, 0, 1], [0, S - 1, 1], [S - 1, S - 1, 1]], float)
        cr = corners @ A.T
        inside = bool(
            np.all(cr >= -0.5)
            and np.all(cr[:, 0] <= self.width_px - 0.5)
            and np.all(cr[:, 1] <= self.height_px - 0.5)
        )
        if not inside and not partial:
            return OUTSIDE
        # Map pixels per patch pixel. Where the map is much finer, read it decimated by a
        # whole factor (exact pixel blocks averaged, so nothing shifts), leaving bilinear
        # to minify by under 2, as the mosaic's pyramid does.
        scale = float(np.sqrt(abs(np.linalg.det(A[:, :2]))))
        decim = int(scale) if scale >= DECIMATE_ABOVE else 1
        margin = 2.0 * decim + 1
        lo = np.floor(cr.min(0) - margin).astype(int)
        hi = np.ceil(cr.max(0) + margin).astype(int) + 1
        c0, c1 = _block_span(int(lo[0]), int(hi[0]), self.width_px, decim)
        r0, r1 = _block_span(int(lo[1]), int(hi[1]), self.height_px, decim)
        if c1 <= c0 or r1 <= r0:  # partial, and wholly off the map
            return SatellitePatch(
                np.zeros((S, S, 3), np.uint8), np.asarray(T_w_prior, float), datum
            )
        out_w, out_h = (c1 - c0) // decim, (r1 - r0) // decim
        img, mask, missing = self.read_window(c0, r0, c1, r1, (out_w, out_h))
        if missing is not None and not partial:
            return missing
        # map pixel (centre coords) -> buffer pixel (pixel-is-area: buffer pixel j covers
        # map pixels [c0 + j d, c0 + (j + 1) d))
        d = float(decim)
        B = np.array([[1 / d, 0, (0.5 - c0) / d - 0.5], [0, 1 / d, (0.5 - r0) / d - 0.5]])
        src = img if mask is None else cv2.merge([*cv2.split(img), mask])
        # black off the map (partial); inside, the block-trimmed edge of a small map repeats
        border = cv2.BORDER_CONSTANT if partial else cv2.BORDER_REPLICATE
        if resid_px <= AFFINE_TOLERANCE_PX:
            M = B[:, :2] @ A
            M[:, 2] += B[:, 2]
            out = cv2.warpAffine(
                src,
                M,
                (S, S),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=border,
                borderValue=0,
            )
        else:
            t = np.arange(S, dtype=float)
            uv = np.stack(np.meshgrid(t, t), -1).reshape(-1, 2)
            col, row = self.patch_to_px(T_w_prior, datum, S, m_per_px, uv)
            mx = (col * B[0, 0] + B[0, 2]).reshape(S, S).astype(np.float32)
            my = (row * B[1, 1] + B[1, 2]).reshape(S, S).astype(np.float32)
            out = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=border)
        if mask is not None:
            if not partial and int(out[..., 3].min()) < 255:
                return "patch touches the map's nodata"
            out = np.ascontiguousarray(out[..., :3])
        return SatellitePatch(out, np.asarray(T_w_prior, float), datum)

    def px_to_latlon(self, col, row) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        """Map pixel (col, row) -> WGS84 (lat, lon) degrees."""
        raise NotImplementedError


def _block_span(lo: int, hi: int, size: int, block: int) -> tuple[int, int]:
    """``[a, b)`` covering ``[lo, hi)`` clipped to ``[0, size)``, a whole number of
    ``block`` pixels long (moved inwards at the map's far edge; shortened on a map smaller
    than that)."""
    a, b = max(lo, 0), min(hi, size)
    if b <= a:
        return a, a
    n = -(-(b - a) // block)
    if a + n * block <= size:
        return a, a + n * block
    if size - n * block >= 0:
        return size - n * block, size
    n = (b - a) // block
    return a, a + n * block


class GeoTiffSource(MapFileSource):
    """An orthophoto GeoTIFF (or any raster GDAL reads with a CRS and a geotransform): 8-bit
    RGB, RGBA, grey or paletted; nodata, alpha and internal masks mark where it has no data.

    ``cache_mb``: GDAL's block cache while reading (GDAL's own default is 5 % of the
    machine's memory, which a long drive over a large file would fill)."""

    def __init__(self, path: str | Path, cache_mb: int = 64):
        import rasterio
        from pyproj import CRS, Transformer
        from rasterio.enums import ColorInterp, MaskFlags

        self.path = Path(path)
        self.cache_bytes = int(cache_mb) * 2**20
        if not self.path.is_file():
            raise InputError(self.path, "map file does not exist")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ds = rasterio.open(self.path)
        except rasterio.errors.RasterioIOError as exc:
            raise InputError(
                self.path, f"not a raster GDAL can read ({str(exc).splitlines()[0]})"
            ) from None
        self._ds = ds
        if ds.crs is None:
            gcps, _ = ds.gcps
            ds.close()
            if gcps:
                raise InputError(
                    self.path,
                    "georeferenced by ground control points only: warp it to a CRS first "
                    "(gdalwarp -t_srs EPSG:... IN OUT)",
                )
            raise InputError(
                self.path,
                "GeoTIFF has no CRS (no coordinate reference system): satfuse cannot place it "
                "(set one with gdal_edit.py -a_srs EPSG:... if the geotransform is right)",
            )
        if ds.transform.is_identity:
            ds.close()
            raise InputError(self.path, f"no geotransform (a CRS, {ds.crs}, but no georeference)")
        if any(d != "uint8" for d in ds.dtypes):
            ds.close()
            raise InputError(
                self.path,
                f"bands of type {ds.dtypes[0]}: satfuse takes 8-bit imagery "
                "(gdal_translate -ot Byte -scale IN OUT)",
            )
        ci = list(ds.colorinterp)
        self._palette = None
        if all(c in ci for c in (ColorInterp.red, ColorInterp.green, ColorInterp.blue)):
            self._bands = [
                ci.index(c) + 1 for c in (ColorInterp.red, ColorInterp.green, ColorInterp.blue)
            ]
        elif ds.count >= 3 and ci[0] != ColorInterp.palette:
            self._bands = [1, 2, 3]
        else:
            self._bands = [1]
            if ci[0] == ColorInterp.palette:
                cmap = ds.colormap(1)
                lut = np.zeros((256, 3), np.uint8)
                for k, rgba in cmap.items():
                    lut[k] = rgba[:3]
                self._palette = lut
        flags = ds.mask_flag_enums
        self._has_mask = not all(f == [MaskFlags.all_valid] for f in flags)
        self.width_px, self.height_px = ds.width, ds.height
        self._crs = CRS.from_wkt(ds.crs.to_wkt())
        self._to_map = Transformer.from_crs("EPSG:4326", self._crs, always_xy=True)
        self._to_wgs84 = Transformer.from_crs(self._crs, "EPSG:4326", always_xy=True)
        self._inv = ~ds.transform
        self._fwd = ds.transform
        self._nodata_text = (
            f"value {ds.nodata:g}"
            if ds.nodata is not None
            else ("alpha band / mask" if self._has_mask else "none (every pixel valid)")
        )

    def __getstate__(self):
        # data-loader workers: each opens the file itself (a GDAL handle is per process)
        state = dict(self.__dict__)
        state["_ds"] = None
        return state

    def _dataset(self):
        if self._ds is None:
            import rasterio

            self._ds = rasterio.open(self.path)
        return self._ds

    def close(self) -> None:
        if self._ds is not None:
            self._ds.close()
            self._ds = None

    def lonlat_to_px(self, lon_deg, lat_deg):
        x, y = self._to_map.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        a, b, c, d, e, f = self._inv[:6]
        x, y = np.asarray(x), np.asarray(y)
        return a * x + b * y + c - 0.5, d * x + e * y + f - 0.5

    def px_to_latlon(self, col, row):
        a, b, c, d, e, f = self._fwd[:6]
        col, row = np.asarray(col, float) + 0.5, np.asarray(row, float) + 0.5
        lon, lat = self._to_wgs84.transform(a * col + b * row + c, d * col + e * row + f)
        return np.asarray(lat), np.asarray(lon)

    def read_window(self, col0, row0, col1, row1, out_wh):
        import rasterio
        from rasterio.enums import Resampling
        from rasterio.windows import Window

        win = Window(col0, row0, col1 - col0, row1 - row0)
        w, h = out_wh
        decimated = (w, h) != (col1 - col0, row1 - row0)
        rs = Resampling.average if decimated else Resampling.nearest
        with rasterio.Env(GDAL_CACHEMAX=self.cache_bytes):
            ds = self._dataset()
            data = ds.read(
                self._bands, window=win, out_shape=(len(self._bands), h, w), resampling=rs
            )
            mask = None
            if self._has_mask:
                # nearest: a decimated pixel is valid where its nearest map pixel is; the
                # warp then declines on any touch of an invalid one
                mask = ds.read_masks(1, window=win, out_shape=(h, w))
        if self._palette is not None:
            img = self._palette[data[0]]
        else:  # band-sequential to pixel-interleaved (cv2.merge: a tenth of a transpose)
            img = cv2.merge([data[0]] * 3 if data.shape[0] == 1 else list(data))
        return img, mask, None

    def ground_m_per_px(self) -> tuple[float, float]:
        """Ground metres of one map pixel east-west and north-south at the map's centre."""
        c, r = (self.width_px - 1) / 2, (self.height_px - 1) / 2
        lat, lon = self.px_to_latlon(np.array([c, c + 1, c]), np.array([r, r, r + 1]))
        enu = geodetic_to_enu(lat, lon, np.zeros(3), Datum(float(lat[0]), float(lon[0])))
        return (
            float(np.hypot(*(enu[1, :2] - enu[0, :2]))),
            float(np.hypot(*(enu[2, :2] - enu[0, :2]))),
        )

    def info(self) -> MapInfo:
        corners_c = np.array([-0.5, self.width_px - 0.5, self.width_px - 0.5, -0.5])
        corners_r = np.array([-0.5, -0.5, self.height_px - 0.5, self.height_px - 0.5])
        lat, lon = self.px_to_latlon(corners_c, corners_r)
        ds = self._dataset()
        name = self._crs.name
        epsg = self._crs.to_epsg()
        crs = f"EPSG:{epsg} ({name})" if epsg else name
        return MapInfo(
            self.path,
            "GeoTIFF" if ds.driver == "GTiff" else f"raster ({ds.driver})",
            crs + (", geographic" if self._crs.is_geographic else ""),
            (self.width_px, self.height_px),
            self.ground_m_per_px(),
            (float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())),
            f"{ds.count} band(s) uint8, bands {self._bands} used"
            + (" (palette)" if self._palette is not None else ""),
            self._nodata_text,
            {"overviews": ", ".join(str(f) for f in ds.overviews(1)) or "none"},
        )


class XyzTileSource(MapFileSource):
    """A folder of XYZ web-map tiles, ``<zoom>/<x>/<y>.png|jpg`` (Web Mercator; y counted
    from the north, as tile downloaders, QGIS and ``gdal2tiles.py --xyz`` write them).

    ``zoom``: which zoom to read (needed when the folder holds several). Tiles are decoded
    on demand and the last ``cache_tiles`` kept (LRU). PNG alpha marks where there is no data.
    """

    EXTENSIONS = (".png", ".jpg", ".jpeg", ".webp")

    def __init__(self, root: str | Path, zoom: int | None = None, cache_tiles: int = 256):
        self.path = Path(root)
        if not self.path.is_dir():
            raise InputError(self.path, "tile folder does not exist")
        zooms = sorted(int(p.name) for p in self.path.iterdir() if p.is_dir() and p.name.isdigit())
        if not zooms:
            raise InputError(self.path, "not an XYZ tile folder: no <zoom>/<x>/<y>.png|jpg inside")
        if zoom is None:
            if len(zooms) > 1:
                raise InputError(
                    self.path,
                    f"tiles at zooms {', '.join(map(str, zooms))}: choose one with --zoom",
                )
            zoom = zooms[0]
        self.zoom = int(zoom)
        self._tiles: dict[tuple[int, int], Path] = {}
        zdir = self.path / str(self.zoom)
        if zdir.is_dir():
            for xd in os.scandir(zdir):
                if not (xd.is_dir() and xd.name.isdigit()):
                    continue
                for f in os.scandir(xd.path):
                    stem, ext = os.path.splitext(f.name)
                    if stem.isdigit() and ext.lower() in self.EXTENSIONS:
                        self._tiles[(int(xd.name), int(stem))] = Path(f.path)
        if not self._tiles:
            raise InputError(
                self.path,
                f"no tiles at zoom {self.zoom} (expected {self.zoom}/<x>/<y>.png|jpg; "
                f"zooms present: {', '.join(map(str, zooms))})",
            )
        first = self._tile(*next(iter(self._tiles)))
        self.tile_px = first.shape[0]
        self._cache_n = max(1, int(cache_tiles))
        self._cache: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self.width_px = self.height_px = (2**self.zoom) * self.tile_px
        xs = [x for x, _ in self._tiles]
        ys = [y for _, y in self._tiles]
        self._range = (min(xs), min(ys), max(xs), max(ys))

    def _tile(self, x: int, y: int) -> np.ndarray:
        """Tile (x, y) as ``(T, T, 4)`` uint8 RGBA (alpha 255 where the tile has no alpha)."""
        path = self._tiles[(x, y)]
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint8 or img.shape[0] != img.shape[1]:
            raise InputError(path, "tile is unreadable, not 8-bit or not square")
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGBA)
        elif img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGBA)
        else:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
        if hasattr(self, "tile_px") and img.shape[0] != self.tile_px:
            raise InputError(path, f"tile is {img.shape[0]} px, the folder's are {self.tile_px} px")
        return img

    def _cached(self, x: int, y: int) -> np.ndarray:
        img = self._cache.get((x, y))
        if img is None:
            img = self._tile(x, y)
            self._cache[(x, y)] = img
            while len(self._cache) > self._cache_n:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end((x, y))
        return img

    def lonlat_to_px(self, lon_deg, lat_deg):
        n = (2**self.zoom) * self.tile_px
        lat = np.radians(np.asarray(lat_deg, float))
        col = (np.asarray(lon_deg, float) + 180.0) / 360.0 * n
        row = (1.0 - np.arcsinh(np.tan(lat)) / np.pi) / 2.0 * n
        return col - 0.5, row - 0.5

    def px_to_latlon(self, col, row):
        n = (2**self.zoom) * self.tile_px
        lon = (np.asarray(col, float) + 0.5) / n * 360.0 - 180.0
        y = np.pi * (1.0 - 2.0 * (np.asarray(row, float) + 0.5) / n)
        return np.degrees(np.arctan(np.sinh(y))), lon

    def read_window(self, col0, row0, col1, row1, out_wh):
        T = self.tile_px
        buf = np.zeros((row1 - row0, col1 - col0, 4), np.uint8)
        missing = None
        present = 0
        for ty in range(row0 // T, (row1 - 1) // T + 1):
            for tx in range(col0 // T, (col1 - 1) // T + 1):
                if (tx, ty) not in self._tiles:
                    missing = missing or f"{self.zoom}/{tx}/{ty}"
                    continue
                present += 1
                tile = self._cached(tx, ty)
                a0, b0 = max(col0, tx * T), max(row0, ty * T)
                a1, b1 = min(col1, (tx + 1) * T), min(row1, (ty + 1) * T)
                buf[b0 - row0 : b1 - row0, a0 - col0 : a1 - col0] = tile[
                    b0 - ty * T : b1 - ty * T, a0 - tx * T : a1 - tx * T
                ]
        reason = None
        if missing is not None:
            reason = f"{OUTSIDE} (" + (
                f"tile {missing} missing)" if present else f"no tiles there at zoom {self.zoom})"
            )
        if out_wh != (col1 - col0, row1 - row0):
            buf = cv2.resize(buf, out_wh, interpolation=cv2.INTER_AREA)
        alpha = buf[..., 3]
        mask = None if alpha.min() == 255 else np.ascontiguousarray(alpha)
        return np.ascontiguousarray(buf[..., :3]), mask, reason

    def info(self) -> MapInfo:
        x0, y0, x1, y1 = self._range
        T = self.tile_px
        lat, lon = self.px_to_latlon(
            np.array([x0 * T, (x1 + 1) * T]) - 0.5, np.array([y0 * T, (y1 + 1) * T]) - 0.5
        )
        lat_c = float(lat.mean())
        mpp = web_mercator_m_per_px(lat_c, self.zoom, scale=T / 256)
        return MapInfo(
            self.path,
            "XYZ tiles",
            "EPSG:3857 (WGS 84 / Pseudo-Mercator)",
            ((x1 - x0 + 1) * T, (y1 - y0 + 1) * T),
            (mpp, mpp),
            (float(lon[0]), float(lat[1]), float(lon[1]), float(lat[0])),
            f"{len(self._tiles)} tiles of {T} px",
            "PNG alpha (where tiles have it); missing tiles",
            {"zoom": self.zoom, "tiles x": f"{x0} .. {x1}", "tiles y": f"{y0} .. {y1}"},
        )


# ----------------------------------------------------------------------------- choice


def open_map(path: str | Path, zoom: int | None = None) -> GeoTiffSource | XyzTileSource:
    """A map file: a GeoTIFF (a file) or an XYZ tile folder (a folder; ``zoom`` picks one)."""
    path = Path(path)
    if path.is_dir():
        return XyzTileSource(path, zoom)
    if zoom is not None:
        raise InputError(path, "--zoom is for XYZ tile folders; this is a file")
    return GeoTiffSource(path)


def satellite_source(
    drive, m_per_px: float, path: str | Path | None = None, zoom: int | None = None
) -> SatelliteSource:
    """``path`` (a GeoTIFF or a tile folder) where given; else the drive's mosaic, else
    HighlyAccurate tiles beside its raw-data root, else an error."""
    if path is not None:
        return open_map(path, zoom)
    if zoom is not None:
        raise InputError(drive.path, "--zoom needs --satellite (a tile folder)")
    if (drive.path / "satellite" / "mosaic.json").is_file():
        return MosaicSource(drive.path / "satellite", m_per_px)
    for root in drive.path.parents[1:3]:
        tiles = root / "satmap" / drive.date / drive.name
        if tiles.is_dir():
            return TileSource(tiles, drive)
    raise InputError(
        drive.path,
        "no satellite imagery: expected satellite/mosaic.png + mosaic.json in the drive, "
        "or HighlyAccurate tiles in <root>/satmap/<date>/<drive>/ (or give --satellite MAP)",
    )


def compass_to_yaw_rad(heading_deg: float) -> float:
    """A compass heading (degrees clockwise from north) as the project's yaw (radians
    counter-clockwise from east)."""
    return math.radians(90.0 - float(heading_deg))


def cut_map_patch(
    path: str | Path,
    out_png: str | Path,
    *,
    lat_deg: float,
    lon_deg: float,
    heading_deg: float,
    size_px: int,
    m_per_px: float,
    zoom: int | None = None,
) -> Path:
    """Write the heading-up patch of a map file around (``lat_deg``, ``lon_deg``) as a PNG
    (atomically): the top of the image points along ``heading_deg`` (compass degrees,
    clockwise from north). A patch the map declines is an :class:`InputError` naming it."""
    from .errors import ConfigError
    from .io import atomic_write_bytes

    if not (size_px > 0 and m_per_px > 0 and math.isfinite(m_per_px)):
        raise ConfigError(f"--size and --m-per-px must be positive, got {size_px}, {m_per_px}")
    if not (math.isfinite(heading_deg) and -90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
        raise ConfigError(f"lat {lat_deg}, lon {lon_deg}, heading {heading_deg}: out of range")
    src = open_map(path, zoom)
    T = np.array([0.0, 0.0, compass_to_yaw_rad(heading_deg)])
    p = src.patch(0, T, Datum(float(lat_deg), float(lon_deg)), int(size_px), float(m_per_px))
    if isinstance(p, str):
        w, s, e, n = src.info().bounds_deg
        raise InputError(
            path,
            f"{p} at lat {lat_deg:.7f}, lon {lon_deg:.7f} ({size_px} px at {m_per_px:g} m/px; "
            f"the map covers lon {w:.7f} .. {e:.7f}, lat {s:.7f} .. {n:.7f})",
        )
    ok, png = cv2.imencode(".png", cv2.cvtColor(p.image, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
        raise InputError(out_png, "PNG encoding failed")
    atomic_write_bytes(out_png, png.tobytes())
    return Path(out_png)


def write_georef_geotiff(
    path: str | Path, img_rgb: np.ndarray, geo: GeoRef, *, tiled: bool = True
) -> Path:
    """A north-up raster with its :class:`GeoRef` as a GeoTIFF (deflate), in the
    orthographic projection about the georeference's datum: that projection's x/y are the
    datum's ENU east/north (to a micrometre within a kilometre), so the file places every
    pixel where the mosaic does, in a CRS every GIS reads. Written atomically."""
    import rasterio
    from rasterio.transform import from_origin

    from .io import atomic_write

    d = geo.datum
    crs = (
        f"+proj=ortho +lat_0={d.lat_deg!r} +lon_0={d.lon_deg!r} +x_0=0 +y_0=0 "
        "+datum=WGS84 +units=m +no_defs"
    )
    half = 0.5 * geo.m_per_px
    transform = from_origin(geo.east0_m - half, geo.north0_m + half, geo.m_per_px, geo.m_per_px)
    h, w = img_rgb.shape[:2]
    profile = dict(
        driver="GTiff", width=w, height=h, count=3, dtype="uint8", crs=crs, transform=transform
    )
    profile.update(compress="deflate", tiled=tiled, blockxsize=256, blockysize=256)
    with atomic_write(path, "wb") as f, rasterio.open(f.name, "w", **profile) as ds:
        ds.write(np.ascontiguousarray(img_rgb.transpose(2, 0, 1)))
    return Path(path)
