"""report.md with a table and PNG plots (matplotlib, Agg backend; no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sequences.frames import lateral_longitudinal, wrap_angle
from sequences.io import atomic_write

from .compare import Comparison
from .inputs import Measurements
from .metrics import COVERAGE_LEVELS, coverage_at, coverage_key, position_nees

COLORS = {
    "gps": "tab:orange",
    "crossview": "tab:gray",
    "gps_odometry": "tab:purple",
    "fused_batch": "tab:green",
    "fused_isam2": "tab:blue",
    "ekf": "tab:brown",
    "ekf_rts": "tab:pink",
}


# ----------------------------------------------------------------------------- tables

#: Every column a comparison table can show: header -> (value of a method's metrics, decimals).
COLUMNS: dict[str, tuple] = {
    "median m": (lambda v: v["position_error_m"]["median"], 2),
    "mean m": (lambda v: v["position_error_m"]["mean"], 2),
    "RMSE m": (lambda v: v["position_error_m"]["rmse"], 2),
    "p95 m": (lambda v: v["position_error_m"]["p95"], 2),
    "lat med m": (lambda v: v["lateral_error_m"]["median"], 2),
    "lon med m": (lambda v: v["longitudinal_error_m"]["median"], 2),
    "lat R@1m": (lambda v: v["lateral_recall"]["1m"], 2),
    "lon R@1m": (lambda v: v["longitudinal_recall"]["1m"], 2),
    "yaw med deg": (lambda v: v["yaw_error_deg"]["median"], 2),
    "yaw R@1deg": (lambda v: v["yaw_recall"]["1deg"], 2),
    "cov95": (lambda v: v.get("coverage_95"), 3),
}
#: The printed tables (``satfuse demo``, ``satfuse compare``) and report.md's.
TEXT_COLUMNS = ("median m", "mean m", "p95 m", "lat R@1m", "lon R@1m", "yaw med deg", "cov95")
REPORT_COLUMNS = (
    "median m",
    "mean m",
    "RMSE m",
    "p95 m",
    "lat med m",
    "lon med m",
    "lat R@1m",
    "lon R@1m",
    "yaw med deg",
    "yaw R@1deg",
    "cov95",
)


def method_table(
    methods: dict[str, dict], columns: tuple[str, ...] = TEXT_COLUMNS, markdown: bool = False
) -> list[str]:
    """One row per method of :func:`fusion.metrics.build_metrics`' ``methods``: aligned text
    (header, rule, rows) or a Markdown table. A value a method lacks (coverage without a
    covariance) is left blank, or ``-`` in Markdown."""
    cells = []
    for name, v in methods.items():
        row = [name]
        for col in columns:
            get, dec = COLUMNS[col]
            x = get(v)
            row.append(("-" if markdown else "") if x is None else f"{x:.{dec}f}")
        cells.append(row)
    head = ["method", *columns]
    if markdown:
        return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
            "| " + " | ".join(r) + " |" for r in cells
        ]
    w0 = max([22] + [len(r[0]) for r in cells])
    widths = [max(len(c), 6) + 1 for c in columns]

    def line(r: list[str]) -> str:
        return " ".join(
            [f"{r[0]:{w0}s}"] + [f"{c:>{w}s}" for c, w in zip(r[1:], widths, strict=True)]
        )

    top = line(head)
    return [top, "-" * len(top)] + [line(r) for r in cells]


def consistency_table(methods: dict[str, dict]) -> list[str]:
    """Markdown table of the ``consistency`` blocks of :func:`fusion.metrics.build_metrics`'
    ``methods``, one row per method that has one (empty list: none has)."""
    rows = [(name, v["consistency"]) for name, v in methods.items() if v.get("consistency")]
    if not rows:
        return []
    keys = [coverage_key(p) for p in COVERAGE_LEVELS]
    head = ["method", "frames", *(f"in {k} %" for k in keys), "NEES mean", "NEES median"]

    def cell(x, dec: int) -> str:
        return "-" if x is None or np.isnan(x) else f"{x:.{dec}f}"

    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, c in rows:
        vals = [str(c["frames"]), *(cell(c["coverage"].get(k), 3) for k in keys)]
        vals += [cell(c["nees_mean"], 2), cell(c["nees_median"], 2)]
        lines.append("| " + " | ".join([name, *vals]) + " |")
    return lines


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def plot_trajectories(out: Path, m: Measurements, comp: Comparison) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 8))
    _satellite_background(ax, m)
    if m.truth is not None:
        ax.plot(m.truth[:, 0], m.truth[:, 1], "k-", lw=2.0, label="ground truth")
    for name, p in comp.poses.items():
        style = (
            dict(ls="none", marker=".", ms=1.5) if name in ("gps", "crossview") else dict(lw=1.0)
        )
        ax.plot(p[:, 0], p[:, 1], color=COLORS.get(name), label=name, alpha=0.8, **style)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="best", fontsize=8, markerscale=6)
    ax.set_title(f"{m.name}: trajectories (ENU about the datum)")
    return _save(fig, out / "trajectories.png")


def _satellite_background(ax, m: Measurements, margin_m: float = 60.0, max_px: int = 1600) -> None:
    """Draw the drive's ``satellite/mosaic.png`` under the tracks where one exists.

    The mosaic is georeferenced about its own datum (a synthetic town's centre), the
    tracks about the drive's (its first OXTS fix): the raster's corners are moved into the
    drive's ENU through geodetic coordinates. The two tangent planes differ by a rotation of
    about 1e-5 rad per 100 m between the datums, far below a pixel across a town, so the
    raster stays axis-aligned. Only the part around the tracks is drawn, decimated to at
    most ``max_px`` pixels a side.
    """
    if m.drive_path is None:
        return
    folder = Path(m.drive_path) / "satellite"
    png, js = folder / "mosaic.png", folder / "mosaic.json"
    if not (png.is_file() and js.is_file()):
        return
    from PIL import Image

    from sequences.frames import poses_between_datums
    from sequences.satmap import read_georef

    geo = read_georef(js)
    e0, e1, n0, n1 = geo.extent_enu()
    (E0, N1, _), (E1, N0, _) = poses_between_datums(
        np.array([[e0, n1, 0.0], [e1, n0, 0.0]]), geo.datum, m.datum
    )
    px_e = (E1 - E0) / geo.width_px  # metres per pixel in the drive's ENU
    px_n = (N1 - N0) / geo.height_px
    track = m.truth if m.truth is not None else np.column_stack([m.gps_xy, np.zeros(len(m.gps_xy))])
    track = track[np.isfinite(track).all(axis=1)]
    if track.size == 0:
        return
    lo = track[:, :2].min(axis=0) - margin_m
    hi = track[:, :2].max(axis=0) + margin_m
    c0 = int(np.clip(np.floor((lo[0] - E0) / px_e), 0, geo.width_px))
    c1 = int(np.clip(np.ceil((hi[0] - E0) / px_e), 0, geo.width_px))
    r0 = int(np.clip(np.floor((N1 - hi[1]) / px_n), 0, geo.height_px))
    r1 = int(np.clip(np.ceil((N1 - lo[1]) / px_n), 0, geo.height_px))
    if c1 <= c0 or r1 <= r0:
        return  # the tracks lie off the mosaic
    step = max(1, int(np.ceil(max(c1 - c0, r1 - r0) / max_px)))
    c1 = c0 + (c1 - c0) // step * step  # whole decimated pixels, so the extent stays exact
    r1 = r0 + (r1 - r0) // step * step
    with Image.open(png) as im:
        img = np.asarray(im.convert("RGB").crop((c0, r0, c1, r1)))[::step, ::step]
    extent = (E0 + c0 * px_e, E0 + c1 * px_e, N1 - r1 * px_n, N1 - r0 * px_n)
    ax.imshow(img, extent=extent, origin="upper", alpha=0.8, zorder=0)


def plot_errors_vs_time(out: Path, m: Measurements, comp: Comparison) -> Path:
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t = m.t_s - m.t_s[0]
    for name, p in comp.poses.items():
        e = np.hypot(*(p[:, :2] - m.truth[:, :2]).T)
        y = np.degrees(np.abs(wrap_angle(p[:, 2] - m.truth[:, 2])))
        style = dict(ls="none", marker=".", ms=1) if name in ("gps", "crossview") else dict(lw=0.8)
        a1.plot(t, e, color=COLORS.get(name), label=name, **style)
        a2.plot(t, y, color=COLORS.get(name), **style)
    a1.set_yscale("log")
    a1.set_ylabel("position error (m)")
    a2.set_yscale("log")
    a2.set_ylabel("yaw error (deg)")
    a2.set_xlabel("time since the first frame (s)")
    a1.legend(fontsize=7, ncol=4, markerscale=6)
    return _save(fig, out / "errors_vs_time.png")


def plot_cdfs(out: Path, m: Measurements, comp: Comparison) -> Path:
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for name, p in comp.poses.items():
        ok = np.isfinite(p).all(axis=1)
        e = np.sort(np.hypot(*(p[ok, :2] - m.truth[ok, :2]).T))
        y = np.sort(np.degrees(np.abs(wrap_angle(p[ok, 2] - m.truth[ok, 2]))))
        q = np.arange(1, e.size + 1) / e.size
        a1.plot(e, q, color=COLORS.get(name), label=name)
        a2.plot(y, q, color=COLORS.get(name), label=name)
    a1.set_xscale("log")
    a1.set_xlabel("position error (m)")
    a2.set_xscale("log")
    a2.set_xlabel("yaw error (deg)")
    a1.set_ylabel("share of frames")
    a1.legend(fontsize=8)
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    return _save(fig, out / "error_cdfs.png")


def plot_lateral_longitudinal(out: Path, m: Measurements, comp: Comparison) -> Path:
    plt = _plt()
    names = list(comp.poses)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.4), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        p = comp.poses[name]
        ok = np.isfinite(p).all(axis=1)
        lat, lon = lateral_longitudinal(p[ok, :2], m.truth[ok])
        ax.plot(lat, lon, ".", ms=1, color=COLORS.get(name))
        lim = max(1.0, float(np.percentile(np.abs(np.concatenate([lat, lon])), 98)))
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.axhline(0, color="k", lw=0.5)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("lateral (m)")
    axes[0][0].set_ylabel("longitudinal (m)")
    return _save(fig, out / "lateral_longitudinal.png")


def _covariances(comp: Comparison) -> dict[str, np.ndarray | None]:
    """Per-method world covariances ((N, 2, 2) or (N, 3, 3), None where a method has none)."""
    cov = getattr(comp, "cov", None)
    return cov if cov is not None else getattr(comp, "cov_xy", {})


#: Nominal coverages drawn in calibration.png.
CALIBRATION_LEVELS = np.round(np.arange(0.01, 1.0, 0.01), 2)


def plot_calibration(out: Path, m: Measurements, comp: Comparison) -> Path | None:
    """calibration.png: the share of frames inside each nominal error ellipse of a method's
    position covariance against its nominal probability (2 dof), one line per method with
    a covariance, the four scored levels marked; None (nothing written) where no method has
    one."""
    curves = {}
    for name, cov in _covariances(comp).items():
        if cov is None or name not in comp.poses:
            continue
        _, nees = position_nees(comp.poses[name], cov, m.truth)
        if nees.size:
            curves[name] = nees
    return plot_calibration_curves(
        out / "calibration.png", curves, f"{m.name}: covariance calibration"
    )


def plot_calibration_curves(path: Path, curves: dict[str, np.ndarray], title: str) -> Path | None:
    """The calibration plot of :func:`plot_calibration` from each method's squared
    Mahalanobis distances (``curves[name]`` (K,)); None (nothing written) without a curve."""
    if not curves:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot([0, 1], [0, 1], "k--", lw=0.8, label="consistent")
    marks = np.asarray(COVERAGE_LEVELS)
    for name, nees in curves.items():
        observed = coverage_at(nees, CALIBRATION_LEVELS)
        (line,) = ax.plot(CALIBRATION_LEVELS, observed, color=COLORS.get(name), lw=1.2, label=name)
        ax.plot(marks, coverage_at(nees, marks), "o", ms=3, color=line.get_color())
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_xlabel("nominal coverage of the error ellipse (2-D position)")
    ax.set_ylabel("observed share of frames inside")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


#: The methods per_drive.png shows, where a split's drives have them.
PER_DRIVE_METHODS = ("fused_batch", "fused_isam2", "ekf_rts")


def plot_per_drive_shares(path: Path, per_drive: list[dict]) -> Path:
    """per_drive.png: each drive's median error (top) and share inside the 95 % ellipse
    (bottom) for the fused methods and the EKF + RTS baseline; the rows of
    :func:`fusion.split.pool_folders`' ``per_drive``."""
    plt = _plt()
    names = [r["drive"] for r in per_drive]
    x = np.arange(len(names))
    shown = [k for k in PER_DRIVE_METHODS if any(k in r["methods"] for r in per_drive)]
    width = 0.8 / max(len(shown), 1)
    fig, (ax_m, ax_s) = plt.subplots(
        2, 1, figsize=(max(6.0, 0.55 * len(names) + 2), 6), sharex=True
    )
    for j, k in enumerate(shown):
        med = [(r["methods"].get(k) or {}).get("median_m") for r in per_drive]
        share = [(r["methods"].get(k) or {}).get("coverage_95") for r in per_drive]
        off = (j - (len(shown) - 1) / 2) * width
        kw = {"width": width, "color": COLORS.get(k), "label": k}
        ax_m.bar(x + off, [np.nan if v is None else v for v in med], **kw)
        ax_s.bar(x + off, [np.nan if v is None else v for v in share], **kw)
    ax_s.axhline(0.95, color="k", ls="--", lw=0.8)
    ax_m.set_ylabel("median position error (m)")
    ax_s.set_ylabel("share inside its 95 % ellipse")
    ax_s.set_ylim(0, 1.02)
    ax_s.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    ax_m.legend(fontsize=8)
    for ax in (ax_m, ax_s):
        ax.grid(True, axis="y", alpha=0.3)
    ax_m.set_title("per drive")
    return _save(fig, path)


def write_report(out: Path, m: Measurements, comp: Comparison, metrics: dict) -> Path:
    out = Path(out)
    pngs = [
        plot_trajectories(out, m, comp),
        plot_errors_vs_time(out, m, comp),
        plot_cdfs(out, m, comp),
        plot_lateral_longitudinal(out, m, comp),
    ]
    calibration = plot_calibration(out, m, comp)
    if calibration is not None:
        pngs.append(calibration)
    lines = [
        f"# {m.name}: single-frame vs fused localization",
        "",
        f"{metrics['frames']} frames, {metrics['distance_m']:.0f} m driven; datum "
        f"{m.datum.lat_deg:.7f}, {m.datum.lon_deg:.7f}, {m.datum.alt_m:.2f} m. Errors are absolute "
        "(ENU, no trajectory alignment); lateral/longitudinal in the true vehicle frame.",
        "",
        *method_table(metrics["methods"], REPORT_COLUMNS, markdown=True),
    ]
    tm = metrics["timing"]
    lines += [
        "",
        f"Timing: iSAM2 update p50 {tm['isam2_step_ms']['p50']} ms, p99 {tm['isam2_step_ms']['p99']} ms; "
        f"batch smoothing {tm['batch_s']:.2f} s (marginals {comp.extra.get('batch_marginals_s', float('nan')):.2f} s "
        f"more); EKF {comp.ekf_ms_per_frame:.3f} ms per frame.",
        "",
    ]
    consistency = consistency_table(metrics["methods"])
    if consistency:
        lines += [
            "## Consistency of the claimed covariances",
            "",
            "Share of frames whose true position lies inside each error ellipse; NEES is the "
            "squared Mahalanobis distance of the true 2-D position. A consistent estimate has "
            "NEES mean 2, median 1.39, and 95 % of its frames inside its 95 % ellipse "
            "(every level: calibration.png).",
            "",
            *consistency,
            "",
        ]
    if "lag_check" in metrics:
        from .lag_check import lag_check_lines

        lines += lag_check_lines(metrics["lag_check"])
    lines += inputs_lines(m, comp)
    lines += ["", "## Plots", ""] + [f"![{p.stem}]({p.name})" for p in pngs]
    path = out / "report.md"
    with atomic_write(path) as f:
        f.write("\n".join(lines) + "\n")
    return path


def inputs_lines(m: Measurements, comp: Comparison) -> list[str]:
    """report.md's sections on the inputs left out and the odometry scale calibration."""
    lines = ["## Inputs left out or reported", ""]
    lines += [f"- {ln}" for ln in m.drops.lines()] or ["- nothing"]
    n_off = comp.extra.get("offline_crossview_rows")
    if n_off is not None:
        lines += [
            "",
            f"Cross-view rows: {m.cv_frame.size} for the online methods (crossview.csv), "
            f"{n_off} for the offline ones, crossview, fused_batch and ekf_rts "
            "(crossview_offline.csv: query headings from the whole drive's GPS/odometry "
            "smoother, so rows from the first frame on).",
        ]
    tracker_drops = comp.extra.get("isam2_drops")
    if tracker_drops is not None and tracker_drops.lines():
        lines += ["", "Left out by the online tracker (fused_isam2) only:", ""]
        lines += [f"- {ln}" for ln in tracker_drops.lines()]
    adapt = comp.extra.get("batch_crossview_adapt")
    if adapt is not None:
        lines += ["", "## Cross-view noise level of this drive (fused_batch)", ""]
        lines += [f"- {adapt_line(adapt)}"]
    scale_b = comp.extra.get("batch_odometry_scale")
    if scale_b is not None:
        lines += [
            "",
            "## Odometry scale calibration",
            "",
            f"- batch: scale {scale_b['median']:.4f} (median; {scale_b['min']:.4f} to "
            f"{scale_b['max']:.4f} over the drive), from the first smoothing pass",
        ]
        if "isam2_odometry_scale" in comp.extra:
            lines.append(f"- online: scale {comp.extra['isam2_odometry_scale']:.4f} at the end")
    return lines


def adapt_line(info: dict) -> str:
    """One line on ``crossview.adapt`` (:func:`fusion.smoother.smooth`'s info)."""
    if info.get("ratio") is None:
        return (
            f"{info['rows']} accepted cross-view rows, fewer than crossview.adapt.min_rows: "
            "the covariance is the fitted model's"
        )

    def ax(v) -> str:
        return " / ".join(f"{x:.2f}" for x in v)

    widened = any(x > 1.0 for x in info["applied"])
    return (
        f"residual variance factor over the fit drives' (longitudinal / lateral / yaw): "
        f"{ax(info['ratio'])} from {info['rows']} accepted rows; "
        + (
            f"fused_batch's covariance taken with the rows' variances times {ax(info['applied'])}"
            if widened
            else "at or below the fit drives' on every axis: the fitted covariance kept"
        )
    )
