"""What a drive holds: a summary and a plot of its track (ground truth, GPS, cross-view)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .frames import Datum, geodetic_to_enu
from .kitti_raw import KittiDrive
from .sidecars import read_crossview_csv, read_gps_csv, read_odometry_csv

SIDECARS = ("gps.csv", "odometry.csv", "crossview.csv")


@dataclass
class DriveSummary:
    name: str
    frames: int
    duration_s: float
    distance_m: float | None
    extent_enu_m: tuple[float, float, float, float] | None  # east min/max, north min/max
    datum: Datum | None
    has_ground_truth: bool
    has_images: bool
    has_calib: bool
    sidecars: dict[str, int] = field(default_factory=dict)  # name -> rows
    satellite: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        def yes(b: bool) -> str:
            return "yes" if b else "no"

        out = [
            f"drive          {self.name}",
            f"frames         {self.frames}",
            f"duration       {self.duration_s:.1f} s",
            f"distance       {self.distance_m:.1f} m"
            if self.distance_m is not None
            else "distance       unknown (no ground truth or GPS)",
        ]
        if self.extent_enu_m is not None:
            e0, e1, n0, n1 = self.extent_enu_m
            out.append(f"extent         {e1 - e0:.0f} m east x {n1 - n0:.0f} m north")
        if self.datum is not None:
            out.append(
                f"datum          {self.datum.lat_deg:.7f} {self.datum.lon_deg:.7f} {self.datum.alt_m:.2f}"
            )
        out.append(f"ground truth   {yes(self.has_ground_truth)} (oxts)")
        out.append(
            f"images         {yes(self.has_images)} (image_02); calibration {yes(self.has_calib)}"
        )
        for name in SIDECARS:
            rows = self.sidecars.get(name)
            out.append(f"{name:<14} {'absent' if rows is None else f'{rows} rows'}")
        out.append(f"satellite      {', '.join(self.satellite) if self.satellite else 'none'}")
        return out


def satellite_sources(drive: KittiDrive) -> list[str]:
    """Satellite imagery available for a drive: its mosaic, or HighlyAccurate per-frame tiles."""
    found = []
    if (drive.path / "satellite" / "mosaic.json").is_file():
        found.append("mosaic (satellite/mosaic.png + mosaic.json)")
    # HighlyAccurate keeps ROOT/raw_data/<date>/<drive> beside ROOT/satmap/<date>/<drive>.
    for root in (
        drive.path.parents[1],
        drive.path.parents[2] if len(drive.path.parents) > 2 else None,
    ):
        if root is None:
            continue
        tiles = root / "satmap" / drive.date / drive.name
        if tiles.is_dir():
            n = len(list(tiles.glob("*.png")))
            found.append(f"HighlyAccurate tiles ({n} in {tiles})")
            break
    return found


def drive_datum(drive: KittiDrive, sidecar_dir: Path) -> Datum | None:
    """The drive's datum: first OXTS fix, else first GPS fix, else None."""
    if drive.datum is not None:
        return drive.datum
    gps = sidecar_dir / "gps.csv"
    if gps.is_file():
        g = read_gps_csv(gps)
        if len(g):
            return Datum(float(g.lat_deg[0]), float(g.lon_deg[0]), float(g.alt_m[0]))
    return None


def summarize(drive: KittiDrive, sidecar_dir: Path | None = None) -> DriveSummary:
    sidecar_dir = Path(sidecar_dir or drive.path)
    readers = {
        "gps.csv": read_gps_csv,
        "odometry.csv": read_odometry_csv,
        "crossview.csv": read_crossview_csv,
    }
    sidecars = {
        n: len(readers[n](sidecar_dir / n)) for n in SIDECARS if (sidecar_dir / n).is_file()
    }
    datum = drive_datum(drive, sidecar_dir)
    distance = extent = None
    xy = None
    if drive.has_ground_truth:
        xy = drive.poses_enu(datum)[:, :2]
    elif "gps.csv" in sidecars and datum is not None:
        g = read_gps_csv(sidecar_dir / "gps.csv")
        xy = geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, datum)[:, :2]
    if xy is not None and len(xy):
        distance = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
        extent = (
            float(xy[:, 0].min()),
            float(xy[:, 0].max()),
            float(xy[:, 1].min()),
            float(xy[:, 1].max()),
        )
    t = drive.t_s
    return DriveSummary(
        name=drive.name,
        frames=drive.n_frames,
        duration_s=float(t[-1] - t[0]) if t.size > 1 else 0.0,
        distance_m=distance,
        extent_enu_m=extent,
        datum=datum,
        has_ground_truth=drive.has_ground_truth,
        has_images=drive.has_images,
        has_calib=drive.calib_path is not None,
        sidecars=sidecars,
        satellite=satellite_sources(drive),
    )


def plot_track(drive: KittiDrive, out_png: Path, sidecar_dir: Path | None = None) -> Path:
    """Write a PNG of the drive's track in ENU: ground truth, GPS fixes and cross-view poses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import atomic_write

    sidecar_dir = Path(sidecar_dir or drive.path)
    datum = drive_datum(drive, sidecar_dir)
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    mosaic = drive.path / "satellite" / "mosaic.json"
    if mosaic.is_file() and datum is not None:
        _draw_mosaic(ax, drive.path / "satellite", datum)
    if drive.has_ground_truth:
        p = drive.poses_enu(datum)
        ax.plot(p[:, 0], p[:, 1], "-", color="k", lw=1.5, label="ground truth (OXTS)")
        ax.plot(p[0, 0], p[0, 1], "o", color="g", ms=7, label="start")
    if (sidecar_dir / "gps.csv").is_file() and datum is not None:
        g = read_gps_csv(sidecar_dir / "gps.csv")
        e = geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, datum)
        ax.plot(
            e[:, 0], e[:, 1], ".", color="tab:red", ms=3, alpha=0.7, label=f"GPS ({len(g)} fixes)"
        )
    if (sidecar_dir / "crossview.csv").is_file() and datum is not None:
        c = read_crossview_csv(sidecar_dir / "crossview.csv")
        e = geodetic_to_enu(c.lat_deg, c.lon_deg, np.zeros_like(c.lat_deg), datum)
        ax.plot(
            e[:, 0], e[:, 1], ".", color="tab:blue", ms=2, alpha=0.5, label=f"cross-view ({len(c)})"
        )
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(drive.name)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # a drive with odometry only has nothing to place
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    out_png = Path(out_png)
    with atomic_write(out_png, "wb") as f:
        fig.savefig(f, format="png")
    plt.close(fig)
    return out_png


def _draw_mosaic(ax, sat_dir: Path, datum: Datum) -> None:
    import cv2

    from .satmap import read_georef

    geo = read_georef(sat_dir / "mosaic.json")
    img = cv2.imread(str(sat_dir / "mosaic.png"), cv2.IMREAD_COLOR)
    if img is None:
        return
    # The mosaic may be referenced to another datum (its town's); shift into this one.
    off = geodetic_to_enu(geo.datum.lat_deg, geo.datum.lon_deg, geo.datum.alt_m, datum)
    e0, e1, n0, n1 = geo.extent_enu()
    ax.imshow(
        cv2.cvtColor(img, cv2.COLOR_BGR2RGB),
        extent=(e0 + off[0], e1 + off[0], n0 + off[1], n1 + off[1]),
        interpolation="bilinear",
    )
