"""What a drive without ground truth says about each method's trajectory: selfcheck.json.

Without truth there are no errors: ``smooth``, ``track`` and ``compare`` then write each
method's trajectory and covariance (the TUM and ``.cov.csv`` files) and measure the
trajectories against the drive's own sensors instead:

- GPS residuals: each fix the graph took, minus the method's position at the fix's time
  (the frame's pose moved along the odometry to that time, as the graph attaches the fix),
  in metres: median, RMS, p95.
- Their normalised statistic (NIS-like): ``d2 = r^T (P + s^2 I)^-1 r``, ``P`` the method's
  2-D position covariance at the frame, ``s`` the fix's sigma as the graph weighs it (the
  preset's ``gps.sigma_scale`` and ``default_sigma_m`` applied). For an estimate made
  without the fix, ``d2`` follows chi-square with 2 dof and 95 % of fixes fall inside 5.991
  (``inside_95``). A method that used the fixes (every fused one) leaves smaller, posterior
  residuals, so a consistent one puts more than 95 % inside; a share below 95 % says its
  covariance, or the GPS's sigma, is too small. GPS errors are correlated in time: compare
  methods on one drive rather than against a band computed as if fixes were independent.
- The odometry scale found: the method's distance along the odometry's chords over the
  odometry's own distance, over the whole drive (:func:`fusion.calibration.chord_terms`,
  chords of ``scale_calibration.chord_frames`` frames, bridged intervals left out): 1 for an
  odometry that measures distance right; NaN below ``scale_calibration.min_distance_m``.
- The size of the claimed covariance: the semi-major axis of the 95 % position ellipse
  (median and p95 over frames) and the median yaw sigma.

selfcheck.json::

    {"drive", "frames", "ground_truth": false, "errors": "<why there are none>",
     "datum": {...}, "gps_fixes": int, "odometry_distance_m": float,
     "methods": {NAME: {"frames": int,
                        "gps_residual_m": {"median", "rms", "p95", "fixes"} | null,
                        "gps_nis": {"mean", "median", "inside_95"} | null,
                        "odometry_scale": float | null,
                        "ellipse95_major_m": {"median", "p95"} | null,
                        "yaw_sigma_deg_median": float | null}}}

``gps_residual_m`` is null for the ``gps`` method (it is the fixes) and without fixes;
``gps_nis`` and the covariance figures are null where a method has no covariance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sequences.frames import compose

from .calibration import chord_terms
from .config import FusionConfig
from .graph import dead_reckon
from .inputs import Measurements
from .metrics import CHI2_2DOF_95, _r, write_metrics

SELFCHECK_FILE = "selfcheck.json"
NO_TRUTH_NOTE = (
    "the drive has no ground truth (no oxts/): errors, recalls and their consistency "
    "need it, so none are given; the figures here measure each method against the drive's "
    "own GPS and odometry"
)


def gps_residuals(m: Measurements, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(fix indices (K,), residuals (K, 2))``: fix minus the method's position at the
    fix's time, over the fixes whose frame has an estimate."""
    p = np.asarray(poses, dtype=float)
    at_fix = compose(p[m.gps_frame], m.gps_delta)[:, :2]
    r = np.asarray(m.gps_xy, dtype=float) - at_fix
    ok = np.flatnonzero(np.isfinite(r).all(axis=1))
    return ok, r[ok]


def gps_nis(m: Measurements, poses: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Normalised squared GPS residuals (K,) under the method's position covariance plus the
    fix's own (see the module docstring); fixes at frames without a covariance left out."""
    idx, r = gps_residuals(m, poses)
    c = np.asarray(cov, dtype=float)[m.gps_frame[idx], :2, :2]
    S = 0.5 * (c + np.swapaxes(c, 1, 2)) + np.eye(2) * (m.gps_sigma_m[idx] ** 2)[:, None, None]
    ok = np.isfinite(S).all(axis=(1, 2))
    return np.einsum("ki,kij,kj->k", r[ok], np.linalg.inv(S[ok]), r[ok])


def odometry_scale(m: Measurements, poses: np.ndarray, cfg: FusionConfig) -> float:
    """The method's distance over the odometry's along the odometry's chords (module
    docstring); NaN with less than ``scale_calibration.min_distance_m`` of chords."""
    cal = cfg.odometry.scale_calibration
    n = m.n_frames
    idx = np.arange(0, n, cal.chord_frames)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    num, den, ok = chord_terms(
        np.asarray(poses, dtype=float)[idx], dead_reckon(m.odo_T)[idx], cal.min_chord_m
    )
    bridged = np.concatenate([[0], np.cumsum(np.asarray(m.odo_bridged, dtype=int))])
    ok &= bridged[idx[1:]] == bridged[idx[:-1]]
    total = float(den[ok].sum())
    return float(num[ok].sum()) / total if total >= cal.min_distance_m else float("nan")


def covariance_size(cov: np.ndarray) -> dict:
    """Semi-major axis (m) of the 95 % position ellipse (median, p95 over frames with a
    covariance) and the median yaw sigma (deg, NaN where the yaw has none)."""
    c = np.asarray(cov, dtype=float)
    xy = c[:, :2, :2]
    ok = np.isfinite(xy).all(axis=(1, 2))
    if not ok.any():
        return {"ellipse95_major_m": None, "yaw_sigma_deg_median": None}
    lam = np.linalg.eigvalsh(0.5 * (xy[ok] + np.swapaxes(xy[ok], 1, 2)))[:, -1]
    major = np.sqrt(CHI2_2DOF_95 * np.maximum(lam, 0.0))
    yaw = c[:, 2, 2] if c.shape[1] == 3 else np.full(c.shape[0], np.nan)
    yaw = yaw[np.isfinite(yaw)]
    return {
        "ellipse95_major_m": {"median": _r(np.median(major)), "p95": _r(np.percentile(major, 95))},
        "yaw_sigma_deg_median": _r(np.degrees(np.sqrt(np.median(yaw)))) if yaw.size else None,
    }


def method_selfcheck(
    name: str, m: Measurements, poses: np.ndarray, cov: np.ndarray | None, cfg: FusionConfig
) -> dict:
    """One method's entry of selfcheck.json."""
    p = np.asarray(poses, dtype=float)
    out: dict = {"frames": int(np.isfinite(p).all(axis=1).sum())}
    residual = nis = None
    if name != "gps" and m.gps_t.size:
        _, r = gps_residuals(m, p)
        d = np.hypot(r[:, 0], r[:, 1])
        if d.size:
            residual = {
                "median": _r(np.median(d)),
                "rms": _r(np.sqrt(np.mean(d**2))),
                "p95": _r(np.percentile(d, 95)),
                "fixes": int(d.size),
            }
            if cov is not None:
                d2 = gps_nis(m, p, cov)
                if d2.size:
                    nis = {
                        "mean": _r(np.mean(d2)),
                        "median": _r(np.median(d2)),
                        "inside_95": _r(np.mean(d2 <= CHI2_2DOF_95)),
                    }
    out["gps_residual_m"], out["gps_nis"] = residual, nis
    scale = odometry_scale(m, p, cfg) if name != "gps" else float("nan")
    out["odometry_scale"] = _r(scale) if np.isfinite(scale) else None
    if cov is None:
        out.update({"ellipse95_major_m": None, "yaw_sigma_deg_median": None})
    else:
        out.update(covariance_size(cov))
    return out


def build_selfcheck(
    m: Measurements,
    methods: dict[str, tuple[np.ndarray, np.ndarray | None]],
    cfg: FusionConfig,
) -> dict:
    """The whole selfcheck.json object; ``methods[name] = (poses (N, 3), world covariance
    (N, 2, 2) or (N, 3, 3), or None)``."""
    return {
        "drive": m.name,
        "frames": m.n_frames,
        "ground_truth": False,
        "errors": NO_TRUTH_NOTE,
        "datum": {"lat_deg": m.datum.lat_deg, "lon_deg": m.datum.lon_deg, "alt_m": m.datum.alt_m},
        "gps_fixes": int(m.gps_t.size),
        "odometry_distance_m": _r(np.hypot(m.odo_T[:, 0], m.odo_T[:, 1]).sum()),
        "methods": {name: method_selfcheck(name, m, p, c, cfg) for name, (p, c) in methods.items()},
    }


def write_selfcheck(out_dir: Path, selfcheck: dict) -> Path:
    path = Path(out_dir) / SELFCHECK_FILE
    write_metrics(path, selfcheck)  # NaN as null, atomically
    return path


#: Columns of the selfcheck tables: header -> (value of a method's entry, decimals).
COLUMNS = {
    "GPS res med m": (lambda v: (v["gps_residual_m"] or {}).get("median"), 2),
    "GPS res RMS m": (lambda v: (v["gps_residual_m"] or {}).get("rms"), 2),
    "GPS res p95 m": (lambda v: (v["gps_residual_m"] or {}).get("p95"), 2),
    "in 95 %": (lambda v: (v["gps_nis"] or {}).get("inside_95"), 3),
    "NIS mean": (lambda v: (v["gps_nis"] or {}).get("mean"), 2),
    "odo scale": (lambda v: v["odometry_scale"], 4),
    "ell95 med m": (lambda v: (v["ellipse95_major_m"] or {}).get("median"), 2),
    "yaw sd deg": (lambda v: v["yaw_sigma_deg_median"], 2),
}


def selfcheck_table(methods: dict[str, dict], markdown: bool = False) -> list[str]:
    """One row per method of selfcheck.json's ``methods``: aligned text or Markdown; a value
    a method lacks is blank (``-`` in Markdown)."""
    head = ["method", *COLUMNS]
    rows = [
        [name]
        + [
            ("-" if markdown else "") if (x := get(v)) is None else f"{x:.{dec}f}"
            for get, dec in COLUMNS.values()
        ]
        for name, v in methods.items()
    ]
    if markdown:
        return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
            "| " + " | ".join(r) + " |" for r in rows
        ]
    w0 = max([22] + [len(r[0]) for r in rows])
    widths = [max(len(c), 6) for c in head[1:]]

    def line(r: list[str]) -> str:
        return " ".join(
            [f"{r[0]:{w0}s}"] + [f"{c:>{w}s}" for c, w in zip(r[1:], widths, strict=True)]
        )

    top = line(head)
    return [top, "-" * len(top)] + [line(r) for r in rows]


def log_selfcheck(selfcheck: dict, log) -> None:
    """What smooth, track and compare print for a drive without ground truth."""
    log(f"no ground truth: {selfcheck['errors']}")
    for line in selfcheck_table(selfcheck["methods"]):
        log(line)


def plot_gps_residuals(out: Path, m: Measurements, methods: dict[str, np.ndarray]) -> Path | None:
    """gps_residuals.png: each method's GPS residual (m) against time; None without fixes."""
    from .report import COLORS, _plt, _save

    if m.gps_t.size == 0:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 4))
    for name, p in methods.items():
        if name == "gps":
            continue
        idx, r = gps_residuals(m, p)
        ax.plot(
            m.gps_t[idx] - m.t_s[0],
            np.hypot(r[:, 0], r[:, 1]),
            lw=0.8,
            color=COLORS.get(name),
            label=name,
        )
    ax.set_yscale("log")
    ax.set_xlabel("time since the first frame (s)")
    ax.set_ylabel("GPS residual (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=4)
    ax.set_title(f"{m.name}: fixes against each method (no ground truth)")
    return _save(fig, out / "gps_residuals.png")


def write_selfcheck_report(out: Path, m: Measurements, comp, selfcheck: dict) -> Path:
    """report.md of ``compare`` on a drive without ground truth: the trajectories, the
    selfcheck table, what was left out, and the plots that need no truth."""
    from sequences.io import atomic_write

    from .report import inputs_lines, plot_trajectories

    out = Path(out)
    pngs = [plot_trajectories(out, m, comp)]
    res = plot_gps_residuals(out, m, comp.poses)
    if res is not None:
        pngs.append(res)
    d = m.datum
    lines = [
        f"# {m.name}: the methods side by side, without ground truth",
        "",
        f"No errors: {selfcheck['errors']}. {m.n_frames} frames, "
        f"{selfcheck['gps_fixes']} GPS fixes, {selfcheck['odometry_distance_m']:.0f} m of "
        f"odometry; datum {d.lat_deg:.7f}, {d.lon_deg:.7f}, {d.alt_m:.2f} m.",
        "",
        *selfcheck_table(selfcheck["methods"], markdown=True),
        "",
        "GPS res: each fix minus the method's position at the fix's time (median, RMS, p95). "
        "in 95 %: the share of fixes inside the 95 % ellipse of the method's position "
        "covariance plus the fix's own; NIS mean: the mean normalised squared residual "
        "(2 for an estimate made without the fixes; fused methods used them, so a consistent "
        "one puts more than 95 % inside). odo scale: the method's distance over the "
        "odometry's. ell95: the semi-major axis of the claimed 95 % position ellipse "
        "(median over frames); yaw sd: the median claimed yaw sigma.",
        "",
        *inputs_lines(m, comp),
        "",
        "## Plots",
        "",
        *[f"![{p.stem}]({p.name})" for p in pngs],
    ]
    path = out / "report.md"
    with atomic_write(path) as f:
        f.write("\n".join(lines) + "\n")
    return path
