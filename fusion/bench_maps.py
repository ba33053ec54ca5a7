"""``satfuse bench --only satmap``: map files against the drive's own mosaic, and the memory
of reading a large GeoTIFF patch by patch.

- Patches: the synthetic bench drive's mosaic written as a GeoTIFF (an orthographic CRS
  about its datum, so both cut the same ground), the network's patch (cpu-small: 192 px at
  0.5 m/px) cut at every frame's pose from each; then ``localize`` over the drive through
  each. The ratios are taken inside one run.
- Memory: a GeoTIFF of >= 1 GB uncompressed (tiled, JPEG-compressed, no overviews: every
  decimated read decodes full-resolution blocks) written in a temporary folder, and
  patches cut along a path across all of it in a fresh process; that process's peak RSS.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: The large file: 20480 x 17408 px x 3 bytes = 1.07 GB uncompressed, at 0.2 m/px.
BIG_WH = (20480, 17408)
BIG_M_PER_PX = 0.2


def _patch_ms(source, poses: np.ndarray, datum, size_px: int, m_per_px: float) -> dict:
    """Per-patch milliseconds of ``source`` at ``poses`` (p50, mean), and the declines."""
    ms, declined = [], 0
    for T in poses:
        t0 = time.perf_counter()
        p = source.patch(0, T, datum, size_px, m_per_px)
        ms.append(1000.0 * (time.perf_counter() - t0))
        declined += isinstance(p, str)
    return {
        "patches": len(ms),
        "declined": declined,
        "ms_p50": round(float(np.median(ms)), 3),
        "ms_mean": round(float(np.mean(ms)), 3),
    }


def bench_sources(quick: bool = False) -> dict:
    """Patch time and ``localize`` time per frame, mosaic vs the same mosaic as a GeoTIFF."""
    import cv2

    from sequences.kitti_raw import open_drive
    from sequences.satmap import read_georef
    from sequences.satsource import GeoTiffSource, MosaicSource, write_georef_geotiff
    from sequences.sidecars import read_crossview_csv

    from .demo import DEFAULT_CHECKPOINT, DemoConfig, default_cache_dir, demo_drive, demo_sensors
    from .frontend import NetworkOptions, localize  # torch

    # 200 frames in both modes: the GPS/odometry heading is established after about 70, and
    # localize declines the frames before (quick: fewer localize runs)
    cfg = DemoConfig(frames=200)
    drive_path = demo_drive(cfg, default_cache_dir() / "bench", progress=False)
    side = drive_path.parent.parent / "sidecars-bench"
    demo_sensors(cfg, drive_path, side)
    drive = open_drive(drive_path)
    sat = drive_path / "satellite"
    size_px, m_per_px = 192, 0.5  # cpu-small's patch
    out: dict = {"drive_frames": drive.n_frames, "patch_px": size_px, "m_per_px": m_per_px}
    with tempfile.TemporaryDirectory() as tmp:
        tif = Path(tmp) / "mosaic.tif"
        img = cv2.cvtColor(cv2.imread(str(sat / "mosaic.png")), cv2.COLOR_BGR2RGB)
        geo = read_georef(sat / "mosaic.json")
        write_georef_geotiff(tif, img, geo)
        out["geotiff"] = f"{geo.width_px} x {geo.height_px} px at {geo.m_per_px} m/px, deflate"
        poses = drive.poses_enu()
        t0 = time.perf_counter()
        mosaic = MosaicSource(sat, m_per_px)
        load_mosaic_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        gtiff = GeoTiffSource(tif)
        load_tif_s = time.perf_counter() - t0
        for name, src, load_s in (
            ("mosaic", mosaic, load_mosaic_s),
            ("geotiff", gtiff, load_tif_s),
        ):
            _patch_ms(src, poses[:10], drive.datum, size_px, m_per_px)  # warm caches
            out[f"patch_{name}"] = {
                **_patch_ms(src, poses, drive.datum, size_px, m_per_px),
                "open_s": round(load_s, 3),
            }
        out["patch_ratio_geotiff_over_mosaic"] = round(
            out["patch_geotiff"]["ms_mean"] / out["patch_mosaic"]["ms_mean"], 2
        )
        if not DEFAULT_CHECKPOINT.is_file():
            out["localize"] = {"status": "unavailable", "reason": f"no {DEFAULT_CHECKPOINT}"}
            return out
        # Interleaved (A B B A, quick: A B; each over the drive's first half) after a
        # short untimed warm-up run: the machine's load drifts over minutes, and the first
        # run of a process pays for torch's start.
        half = max(cfg.batch_size, drive.n_frames // 2)
        # per source: wall seconds, CPU seconds of this process (all its threads: the
        # figure another job on the machine disturbs least), frames, frames localized
        sums = {"mosaic": np.zeros(4), "geotiff": np.zeros(4)}
        order = (("warm-up", None, 2 * cfg.batch_size), ("mosaic", None, half))
        order += (("geotiff", tif, half),)
        if not quick:
            order += (("geotiff", tif, half), ("mosaic", None, half))
        for k, (name, satellite, frames) in enumerate(order):
            cpu0 = time.process_time()
            res = localize(
                drive_path,
                DEFAULT_CHECKPOINT,
                Path(tmp) / f"{name}{k}.csv",
                sidecar_dir=side,
                batch_size=cfg.batch_size,
                progress=False,
                max_frames=frames,
                network=NetworkOptions(threads=cfg.threads, satellite=satellite),
            )
            if name in sums:
                cpu_s = time.process_time() - cpu0
                sums[name] += (res.seconds, cpu_s, res.frames, res.rows_written)
        runs = {
            name: {
                "frames": int(f),
                "localized": int(loc),
                "ms_per_frame": round(1000.0 * sec / max(f, 1), 1),
                "cpu_ms_per_frame": round(1000.0 * cpu / max(f, 1), 1),
            }
            for name, (sec, cpu, f, loc) in sums.items()
        }
        a = read_crossview_csv(Path(tmp) / "mosaic1.csv")
        b = read_crossview_csv(Path(tmp) / "geotiff2.csv")
        out["localize_mosaic"], out["localize_geotiff"] = runs["mosaic"], runs["geotiff"]
        if not runs["mosaic"]["localized"]:
            out["localize_note"] = "no frame localized: no ratio"
            return out
        for key in ("ms_per_frame", "cpu_ms_per_frame"):
            out[f"localize_ratio_geotiff_over_mosaic_{key}"] = round(
                runs["geotiff"][key] / runs["mosaic"][key], 3
            )
        # the difference the source makes, less exposed to the machine's load than the
        # ratio of two long runs: the extra patch time as a share of a localized frame
        extra_ms = out["patch_geotiff"]["ms_p50"] - out["patch_mosaic"]["ms_p50"]
        out["patch_extra_share_of_localize_frame"] = round(
            extra_ms / runs["mosaic"]["ms_per_frame"], 4
        )
        if len(a) == len(b) and len(a):
            from sequences.frames import Datum, geodetic_to_enu

            d0 = Datum(float(a.lat_deg[0]), float(a.lon_deg[0]))
            ea = geodetic_to_enu(a.lat_deg, a.lon_deg, 0 * a.lat_deg, d0)
            eb = geodetic_to_enu(b.lat_deg, b.lon_deg, 0 * b.lat_deg, d0)
            gap = np.hypot(*(ea[:, :2] - eb[:, :2]).T)
            out["localize_position_gap_m"] = {
                "p50": round(float(np.median(gap)), 3),
                "max": round(float(gap.max()), 3),
            }
    out["note"] = (
        "patch: one heading-up patch per frame at the drive's true poses; localize (runs "
        "interleaved mosaic, GeoTIFF, GeoTIFF, mosaic over the drive's first half): ground "
        f"images, patches and the network (cpu-small, batch {cfg.batch_size}, {cfg.threads} "
        "threads) with the GPS/odometry prior pass; the position gap compares the two "
        "localize outputs (different decimation filters: Gaussian pyramid vs block average)"
    )
    return out


_WRITE_BIG = """
import sys, numpy as np, rasterio, cv2
from rasterio.transform import from_origin
from rasterio.windows import Window
path, w, h, m = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
tex = cv2.cvtColor(cv2.imread(sys.argv[5]), cv2.COLOR_BGR2RGB)
profile = dict(driver="GTiff", width=w, height=h, count=3, dtype="uint8", crs="EPSG:32632",
               transform=from_origin(400000.0, 5500000.0, m, m), tiled=True, blockxsize=512,
               blockysize=512, compress="jpeg", photometric="ycbcr", jpeg_quality=90,
               BIGTIFF="IF_SAFER")
rows = 512
with rasterio.Env(GDAL_NUM_THREADS="ALL_CPUS"), rasterio.open(path, "w", **profile) as ds:
    for r0 in range(0, h, rows):
        n = min(rows, h - r0)
        ys = np.arange(r0, r0 + n) % tex.shape[0]
        xs = np.arange(w) % tex.shape[1]
        block = tex[ys][:, xs]
        ds.write(np.ascontiguousarray(block.transpose(2, 0, 1)), window=Window(0, r0, w, n))
"""

_READ_BIG = """
import json, sys, time, numpy as np
from sequences.frames import Datum
from sequences.satsource import GeoTiffSource
path, n, size_px, m = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
def peak_mib():
    # VmHWM: this process image's own peak (ru_maxrss would carry the parent's over exec)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
src = GeoTiffSource(path)
info = src.info()
base_mib = peak_mib()
lat, lon = info.centre_deg
datum = Datum(lat, lon)
# inset by a patch side: the UTM grid is turned about 1 deg from ENU north here
half_e = 0.5 * info.size_px[0] * info.m_per_px[0] - 1.5 * size_px * m
half_n = 0.5 * info.size_px[1] * info.m_per_px[1] - 1.5 * size_px * m
# a lawn-mower path over the whole file: every block is decoded at least once
k = np.arange(n)
lanes = 8
east = -half_e + 2 * half_e * ((k * lanes / n) % 1.0)
north = -half_n + 2 * half_n * (np.floor(k * lanes / n) / (lanes - 1))
yaw = (k * 0.37) % (2 * np.pi)
t0 = time.perf_counter()
declined = 0
for e, nn, y in zip(east, north, yaw):
    declined += isinstance(src.patch(0, np.array([e, nn, y]), datum, size_px, m), str)
s = time.perf_counter() - t0
print(json.dumps({"patches": n, "declined": declined, "ms_per_patch": round(1000 * s / n, 2),
  "peak_rss_after_open_mib": round(base_mib, 1),
  "peak_rss_mib": round(peak_mib(), 1)}))
"""


def bench_big_geotiff(quick: bool = False) -> dict:
    """Peak RSS of cutting patches across a >= 1 GB GeoTIFF (a fresh process)."""
    from .demo import DemoConfig, default_cache_dir, demo_drive

    drive_path = demo_drive(DemoConfig(frames=200), default_cache_dir() / "bench", progress=False)
    texture = drive_path / "satellite" / "mosaic.png"
    w, h = BIG_WH
    with tempfile.TemporaryDirectory() as tmp:
        tif = Path(tmp) / "big.tif"
        t0 = time.perf_counter()
        code = [sys.executable, "-c", _WRITE_BIG, str(tif), str(w), str(h), str(BIG_M_PER_PX)]
        res = subprocess.run([*code, str(texture)], capture_output=True, text=True, timeout=1800)
        if res.returncode != 0:
            raise RuntimeError(f"writing the large GeoTIFF failed: {res.stderr.strip()[-300:]}")
        write_s = time.perf_counter() - t0
        n = 150 if quick else 400
        code = [sys.executable, "-c", _READ_BIG, str(tif), str(n), "192", "0.5"]
        res = subprocess.run(code, capture_output=True, text=True, timeout=1800)
        if res.returncode != 0:
            raise RuntimeError(f"reading the large GeoTIFF failed: {res.stderr.strip()[-300:]}")
        read = json.loads(res.stdout.strip().splitlines()[-1])
        return {
            "uncompressed_mib": round(w * h * 3 / 2**20, 1),
            "file_mib": round(tif.stat().st_size / 2**20, 1),
            "size_px": [w, h],
            "m_per_px": BIG_M_PER_PX,
            "write_s": round(write_s, 1),
            "patch_px": 192,
            "patch_m_per_px": 0.5,
            **read,
            "note": "tiled 512 px, JPEG (YCbCr, quality 90), no overviews; patches on a "
            "lawn-mower path over the whole file; GDAL block cache 64 MB (GeoTiffSource)",
        }


def bench_satmap(quick: bool = False) -> dict:
    """The ``satmap`` section: :func:`bench_sources` and :func:`bench_big_geotiff`."""
    out = bench_sources(quick)
    try:
        out["big_geotiff"] = bench_big_geotiff(quick)
    except Exception as exc:  # recorded, the rest of the section stands
        out["big_geotiff"] = {"status": "failed", "reason": f"{exc.__class__.__name__}: {exc}"}
    return out
