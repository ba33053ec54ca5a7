"""Accuracy of trajectories against ground truth, and the metrics.json schema.

Errors are absolute, in the world (ENU) frame, with no alignment of the trajectory
(alignment would hide exactly what a satellite anchor fixes). Lateral / longitudinal
errors are in the true vehicle frame; recalls are fractions in [0, 1]. Frames where a
method has no estimate (NaN) are left out of its figures.

Consistency is scored on the 2-D position: the squared Mahalanobis distance (NEES) of each
frame's true position under the method's world-frame (east, north) covariance, the xy
block of an (N, 2, 2) or (N, 3, 3) covariance, symmetrised as ``(C + C^T) / 2`` (the form
``fusion/outputs.py`` writes). ``coverage`` is the share of frames inside the method's
50 / 68 / 95 / 99 % error ellipses (chi-square, 2 dof: threshold ``-2 ln(1 - p)``);
``coverage_95`` repeats its "95" entry. A consistent estimate has NEES mean 2 and median
2 ln 2 = 1.386. Frames with a NaN estimate or a NaN / inf xy covariance are left out
(``frames`` counts the rest); a covariance that is not positive definite counts as outside
every ellipse (NEES inf). Both keys are absent where a method has no covariance.

metrics.json::

    {"drive", "frames", "distance_m", "datum": {...},
     "methods": {NAME: {"position_error_m": {"mean","median","rmse","p95"},
                        "lateral_error_m": {"mean","median"},
                        "longitudinal_error_m": {"mean","median"},
                        "lateral_recall": {"1m","3m","5m"},
                        "longitudinal_recall": {"1m","3m","5m"},
                        "yaw_error_deg": {"mean","median"},
                        "yaw_recall": {"1deg","3deg","5deg"},
                        "coverage_95": float,
                        "consistency": {"coverage": {"50","68","95","99"},
                                        "nees_mean", "nees_median", "frames": int}}},
     "timing": {"isam2_step_ms": {"p50","p99"}, "batch_s": float},
     "lag_check": {"frames", "every", "fused_batch": ENTRY,          (compare --lag-check)
                   "lags_s": {LAG: {"frames", "online_method", "online": ENTRY,
                                    "batch_so_far": ENTRY, "fused_batch": ENTRY}}},
     "crossview_adapt": {"rows", "ratio": [3] | null, "residual_factors": [3],
                         "applied": [3]}}                   (crossview.adapt enabled)

ENTRY is a method's object as under "methods", on the sampled frames (fusion/lag_check.py).
NAME is one of :data:`METHODS` or an online fixed-lag output ``fused_isam2_lag<S>s``
(``S`` the lag in seconds, ``%g``-formatted: ``fused_isam2_lag2s``, ``fused_isam2_lag0.5s``;
:func:`lag_method_name`).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from sequences.frames import Datum, lateral_longitudinal, wrap_angle
from sequences.io import atomic_write

METHODS = (
    "gps",
    "crossview",
    "gps_odometry",
    "fused_batch",
    "fused_isam2",
    "fused_isam2_final",
    "ekf",
    "ekf_rts",
    "tracking_loop",
)
LAG_METHOD = re.compile(r"fused_isam2_lag(\d+(?:\.\d+)?)s")
CHI2_1DOF_MEDIAN = 0.454936423119572  # median of chi-square with 1 dof
CHI2_2DOF_MEDIAN = 2.0 * math.log(2.0)  # chi-square (2 dof) is exponential with mean 2
CHI2_2DOF_95 = 5.991464547107979  # 95 % of chi-square with 2 dof (the 95 % ellipse)
CHI2_2DOF_999 = 13.815510557964274  # 99.9 % of chi-square with 2 dof
CHI2_3DOF_999 = 16.266236196238129  # 99.9 % of chi-square with 3 dof (the tracker's gate)
#: Nominal probabilities of the error ellipses scored in metrics.json's ``consistency``.
COVERAGE_LEVELS = (0.50, 0.68, 0.95, 0.99)
CONSISTENCY_KEYS = {"coverage", "nees_mean", "nees_median", "frames"}


def lag_method_name(lag_s: float) -> str:
    """Method name of an online fixed-lag output with a lag of ``lag_s`` seconds."""
    return f"fused_isam2_lag{lag_s:g}s"


def is_known_method(name: str) -> bool:
    """Whether ``name`` is one of :data:`METHODS` or a fixed-lag name with a positive lag."""
    if name in METHODS:
        return True
    m = LAG_METHOD.fullmatch(name)
    return m is not None and float(m.group(1)) > 0.0


def coverage_key(p: float) -> str:
    """metrics.json's key of the nominal probability ``p``: 0.95 -> "95"."""
    return f"{100.0 * p:g}"


def chi2_2dof_threshold(p: float | np.ndarray) -> float | np.ndarray:
    """Squared Mahalanobis radius of the ``p`` error ellipse in 2-D: ``-2 ln(1 - p)``."""
    return -2.0 * np.log1p(-np.asarray(p, dtype=float))


def per_frame_errors(est: np.ndarray, truth: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame absolute errors (m, m, m, deg) over frames with an estimate."""
    est = np.asarray(est, dtype=float)
    ok = np.isfinite(est).all(axis=1)
    e, t = est[ok], np.asarray(truth, dtype=float)[ok]
    lat, lon = lateral_longitudinal(e[:, :2], t)
    return {
        "frames": np.flatnonzero(ok),
        "position": np.hypot(*(e[:, :2] - t[:, :2]).T),
        "lateral": np.abs(lat),
        "longitudinal": np.abs(lon),
        "yaw_deg": np.degrees(np.abs(wrap_angle(e[:, 2] - t[:, 2]))),
    }


def coverage_95(est: np.ndarray, cov_xy: np.ndarray, truth: np.ndarray) -> float:
    """Share of frames whose true position lies inside the 95% ellipse of ``cov_xy``
    ((N, 2, 2), or (N, 3, 3) whose xy block is used); NaN without a scored frame."""
    _, nees = position_nees(est, cov_xy, truth)
    return float(coverage_at(nees, 0.95))


def position_nees(
    est: np.ndarray, cov: np.ndarray, truth: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances of the true positions under the claimed covariances.

    ``est`` and ``truth`` are (N, 3) world poses (x_m, y_m, yaw_rad), ``cov`` is (N, 2, 2)
    or (N, 3, 3) in the world frame (only its symmetrised xy block, m^2, is used). Frames
    with a NaN estimate or a NaN / inf xy covariance are left out. Returns ``(frames (K,)
    indices into N, nees (K,))``; a covariance that is not positive definite gives inf.
    """
    est = np.asarray(est, dtype=float)
    truth = np.asarray(truth, dtype=float)
    c = np.asarray(cov, dtype=float)
    if c.ndim != 3 or c.shape[1:] not in ((2, 2), (3, 3)) or c.shape[0] != est.shape[0]:
        raise ValueError(
            f"cov must be (N, 2, 2) or (N, 3, 3) with N = {est.shape[0]}, got {c.shape}"
        )
    c = c[:, :2, :2]
    ok = np.isfinite(est).all(axis=1) & np.isfinite(c).all(axis=(1, 2))
    frames = np.flatnonzero(ok)
    a, b, d = c[ok, 0, 0], 0.5 * (c[ok, 0, 1] + c[ok, 1, 0]), c[ok, 1, 1]
    dx, dy = (truth[ok, :2] - est[ok, :2]).T
    det = a * d - b * b
    pd = (a > 0.0) & (det > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nees = np.where(pd, (d * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det, np.inf)
    return frames, nees


def coverage_at(nees: np.ndarray, p: float | np.ndarray) -> float | np.ndarray:
    """Share of ``nees`` (K,) inside the nominal ``p`` ellipse (2 dof), for a scalar or an
    array of probabilities; NaN where ``nees`` is empty."""
    nees = np.asarray(nees, dtype=float)
    thr = chi2_2dof_threshold(p)
    if nees.size == 0:
        return np.full(np.shape(thr), np.nan) if np.ndim(thr) else float("nan")
    share = np.mean(nees[:, None] <= np.atleast_1d(thr)[None, :], axis=0)
    return share if np.ndim(thr) else float(share[0])


def position_consistency(
    est: np.ndarray, cov: np.ndarray, truth: np.ndarray, levels: tuple[float, ...] = COVERAGE_LEVELS
) -> dict:
    """Consistency of a method's position covariances (see :func:`position_nees` for shapes):
    ``{"frames": (K,) indices, "nees": (K,), "coverage": {p: share}, "nees_mean",
    "nees_median"}``, the NEES figures NaN without a scored frame."""
    frames, nees = position_nees(est, cov, truth)
    shares = coverage_at(nees, np.asarray(levels, dtype=float))
    empty = nees.size == 0
    return {
        "frames": frames,
        "nees": nees,
        "coverage": {float(p): float(v) for p, v in zip(levels, shares, strict=True)},
        "nees_mean": float("nan") if empty else float(np.mean(nees)),
        "nees_median": float("nan") if empty else float(np.median(nees)),
    }


def _mahalanobis2(d: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance (N,) of vectors ``d`` (N, k) under ``cov`` (N, k, k)."""
    return np.einsum("ni,nij,nj->n", d, np.linalg.inv(cov), d)


def error_correlation_s(err: np.ndarray, dt_s: float, max_lag: int = 200) -> float:
    """Correlation time (s) of a front end's signed error on a regular frame grid: the lag at
    which its normalised autocorrelation first falls to 1/e (linear between lags), the
    ``crossview.error_correlation_s`` of a fusion preset. ``err`` (N,) has NaN where a frame
    has no row or the row is left out (failures, say); pairs count where both ends exist.
    Returns ``max_lag * dt_s`` when it never falls that far, NaN without two rows."""
    x = np.asarray(err, dtype=float)
    ok = np.isfinite(x)
    if ok.sum() < 2:
        return float("nan")
    x = np.where(ok, x - x[ok].mean(), 0.0)
    var = float(np.mean(x[ok] ** 2))
    if var <= 0.0:
        return float("nan")
    target = math.exp(-1.0)
    prev_lag, prev = 0, 1.0
    for lag in range(1, min(max_lag, x.size - 1) + 1):
        both = ok[:-lag] & ok[lag:]
        if not both.any():
            continue  # no pair at this lag: interpolate from the last lag that had one
        r = float(np.mean((x[:-lag] * x[lag:])[both])) / var
        if r <= target:  # prev > target >= r: the crossing lies between prev_lag and lag
            return (prev_lag + (lag - prev_lag) * (prev - target) / (prev - r)) * dt_s
        prev_lag, prev = lag, r
    return max_lag * dt_s


def autocorrelation(err: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised autocorrelation ``(max_lag + 1,)`` of a signed error on a regular frame
    grid (NaN where a frame has no value; pairs count where both ends exist; NaN at a lag
    without pairs). Lag 0 is 1."""
    x = np.asarray(err, dtype=float)
    ok = np.isfinite(x)
    out = np.full(max_lag + 1, np.nan)
    if ok.sum() < 2:
        return out
    x = np.where(ok, x - x[ok].mean(), 0.0)
    var = float(np.mean(x[ok] ** 2))
    if var <= 0.0:
        return out
    out[0] = 1.0
    for lag in range(1, min(max_lag, x.size - 1) + 1):
        both = ok[:-lag] & ok[lag:]
        if both.any():
            out[lag] = float(np.mean((x[:-lag] * x[lag:])[both])) / var
    return out


def integrated_correlation_s(err: np.ndarray, dt_s: float, max_lag: int = 200) -> float:
    """The correlation time (s) of the AR(1) process whose variance of a long mean equals
    that of ``err`` (N,) on a regular frame grid: from the integrated autocorrelation
    ``T = dt (1/2 + sum_k rho_k)``, summed over the initial run of positive lags (up to
    ``max_lag``; lags without pairs are skipped), the AR(1) coefficient with
    ``(1 + rho) / (1 - rho) = 2 T / dt``. Unlike the 1/e time it feels a long tail of the
    autocorrelation (an error that persists over a drive), which is what the AR(1)
    inflation of a fusion preset must cover. NaN without two rows."""
    r = autocorrelation(err, max_lag)
    if not np.isfinite(r[0]):
        return float("nan")
    total = 0.5
    for v in r[1:]:
        if not np.isfinite(v):
            continue
        if v <= 0.0:
            break
        total += v
    k = 2.0 * total  # (1 + rho) / (1 - rho)
    if k <= 1.0 + 1e-12:
        return 0.0
    rho = (k - 1.0) / (k + 1.0)
    return float(-dt_s / np.log(rho))


def core_variance_scale(err_xy: np.ndarray, cov_xy: np.ndarray) -> float:
    """Factor for a front end's claimed position covariances ``cov_xy`` (N, 2, 2) that puts
    the median squared Mahalanobis distance of its errors ``err_xy`` (N, 2) at chi-square's
    (2 dof) median: the size of the Gaussian core of its errors, the part a fusion with a
    robust kernel should trust in full (the kernel handles the tail). A covariance
    calibrated for 95 % coverage of heavy-tailed errors is wider than that core. Failures
    need not be picked out first: the median feels them only through their share f (it then
    reads the core's 0.5 / (1 - f) quantile, 1.2x the variance at f = 0.1), so the factor
    errs on the wide side. NaN without rows."""
    e = np.asarray(err_xy, dtype=float)
    c = np.asarray(cov_xy, dtype=float)
    ok = np.isfinite(e).all(axis=1) & np.isfinite(c).all(axis=(1, 2))
    if not ok.any():
        return float("nan")
    return float(np.median(_mahalanobis2(e[ok], c[ok])) / CHI2_2DOF_MEDIAN)


def crossview_error_stats(drives, inlier_m: float = 5.0) -> dict:
    """What a fusion preset needs to know about a cross-view front end, measured on drives
    with ground truth (ones the fused figures are not reported on): its errors, the coverage
    of its claimed 95 % ellipses, ``core_variance_scale`` (for ``crossview.cov_scale``) and
    the correlation time of its lateral and longitudinal errors over the rows within
    ``inlier_m`` of the truth (for ``crossview.error_correlation_s``; failures would
    otherwise dominate the autocorrelation), pooled over ``drives``: a sequence of
    ``(t_s (N,), truth (N, 3), frame (K,) indexing t_s, pose (K, 3), cov (K, 3, 3))``, rows
    in the world frame."""
    err_xy, cov_xy, dist, lat, lon, grids = [], [], [], [], [], []
    dt_s = float("nan")
    max_lag = 200
    for t_s, truth, frame, pose, cov in drives:
        t_s, truth = np.asarray(t_s, dtype=float), np.asarray(truth, dtype=float)
        frame, pose = np.asarray(frame, dtype=int), np.asarray(pose, dtype=float)
        t = truth[frame]
        e = pose[:, :2] - t[:, :2]
        d = np.hypot(e[:, 0], e[:, 1])
        la, lo = lateral_longitudinal(pose[:, :2], t)
        if t_s.size > 1 and not np.isfinite(dt_s):
            dt_s = float(np.median(np.diff(t_s)))
        grid = np.full((2, t_s.size + max_lag + 1), np.nan)  # NaN tail: no pair spans drives
        inl = d <= inlier_m
        grid[0, frame[inl]], grid[1, frame[inl]] = la[inl], lo[inl]
        err_xy.append(e), cov_xy.append(np.asarray(cov, dtype=float)[:, :2, :2])
        dist.append(d), lat.append(la), lon.append(lo), grids.append(grid)
    if not dist or sum(d.size for d in dist) == 0:
        raise ValueError("no cross-view rows to measure")
    err_xy, cov_xy, dist = np.concatenate(err_xy), np.concatenate(cov_xy), np.concatenate(dist)
    lat, lon, grid = np.concatenate(lat), np.concatenate(lon), np.concatenate(grids, axis=1)
    return {
        "drives": len(grids),
        "rows": int(dist.size),
        "position_error_m": {"mean": _r(dist.mean()), "median": _r(np.median(dist))},
        "lateral_bias_m": _r(lat.mean()),
        "longitudinal_bias_m": _r(lon.mean()),
        "claimed_coverage_95": _r(coverage_95(err_xy, cov_xy, np.zeros_like(err_xy))),
        "core_variance_scale": _r(core_variance_scale(err_xy, cov_xy)),
        "inlier_m": float(inlier_m),
        "inlier_rows": int((dist <= inlier_m).sum()),
        "error_correlation_s": {
            "lateral": _r(error_correlation_s(grid[0], dt_s, max_lag)),
            "longitudinal": _r(error_correlation_s(grid[1], dt_s, max_lag)),
        },
    }


def _r(x: float) -> float:
    return float(round(float(x), 6))


def method_metrics(est: np.ndarray, truth: np.ndarray, cov_xy: np.ndarray | None = None) -> dict:
    """One method's entry of metrics.json; ``est``, ``truth`` (N, 3), ``cov_xy`` (N, 2, 2) or
    (N, 3, 3) world-frame covariances (xy block scored) or None."""
    e = per_frame_errors(est, truth)
    p, la, lo, y = e["position"], e["lateral"], e["longitudinal"], e["yaw_deg"]
    if p.size == 0:
        nan = float("nan")
        p = la = lo = y = np.array([nan])
    out = {
        "position_error_m": {
            "mean": _r(p.mean()),
            "median": _r(np.median(p)),
            "rmse": _r(np.sqrt(np.mean(p**2))),
            "p95": _r(np.percentile(p, 95)),
        },
        "lateral_error_m": {"mean": _r(la.mean()), "median": _r(np.median(la))},
        "longitudinal_error_m": {"mean": _r(lo.mean()), "median": _r(np.median(lo))},
        "lateral_recall": {f"{r}m": _r(np.mean(la <= r)) for r in (1, 3, 5)},
        "longitudinal_recall": {f"{r}m": _r(np.mean(lo <= r)) for r in (1, 3, 5)},
        "yaw_error_deg": {"mean": _r(y.mean()), "median": _r(np.median(y))},
        "yaw_recall": {f"{r}deg": _r(np.mean(y <= r)) for r in (1, 3, 5)},
    }
    if cov_xy is not None:
        c = position_consistency(est, cov_xy, truth)
        out["coverage_95"] = _r(c["coverage"][0.95])
        out["consistency"] = {
            "coverage": {coverage_key(p): _r(v) for p, v in c["coverage"].items()},
            "nees_mean": _r(c["nees_mean"]),
            "nees_median": _r(c["nees_median"]),
            "frames": int(c["frames"].size),
        }
    return out


def distance_m(truth: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(np.asarray(truth)[:, :2], axis=0).T)))


def build_metrics(
    drive: str,
    truth: np.ndarray,
    methods: dict[str, tuple[np.ndarray, np.ndarray | None]],
    isam2_step_ms: np.ndarray,
    batch_s: float,
    datum: Datum | None = None,
) -> dict:
    """The whole metrics.json object; ``methods[name] = (poses (N, 3), cov (N, 2, 2) or
    (N, 3, 3) world-frame, or None)``."""
    steps = np.asarray(isam2_step_ms, dtype=float)
    out = {
        "drive": drive,
        "frames": int(np.asarray(truth).shape[0]),
        "distance_m": _r(distance_m(truth)),
        "methods": {name: method_metrics(est, truth, cov) for name, (est, cov) in methods.items()},
        "timing": {
            "isam2_step_ms": {
                "p50": _r(np.percentile(steps, 50)) if steps.size else None,
                "p99": _r(np.percentile(steps, 99)) if steps.size else None,
            },
            "batch_s": _r(batch_s),
        },
    }
    if datum is not None:
        out["datum"] = {"lat_deg": datum.lat_deg, "lon_deg": datum.lon_deg, "alt_m": datum.alt_m}
    return out


def _clean(o):
    """NaN/inf are not JSON: write them as null."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def write_metrics(path: str | Path, metrics: dict) -> None:
    with atomic_write(path) as f:
        json.dump(_clean(metrics), f, indent=2)
        f.write("\n")


def check_schema(metrics: dict) -> list[str]:
    """Problems of a metrics object against the schema (empty list: conforms)."""
    problems = []
    for key, typ in (
        ("drive", str),
        ("frames", int),
        ("distance_m", float),
        ("methods", dict),
        ("timing", dict),
    ):
        if not isinstance(metrics.get(key), typ):
            problems.append(f"{key}: missing or not {typ.__name__}")
    want = {
        "position_error_m": {"mean", "median", "rmse", "p95"},
        "lateral_error_m": {"mean", "median"},
        "longitudinal_error_m": {"mean", "median"},
        "lateral_recall": {"1m", "3m", "5m"},
        "longitudinal_recall": {"1m", "3m", "5m"},
        "yaw_error_deg": {"mean", "median"},
        "yaw_recall": {"1deg", "3deg", "5deg"},
    }
    entries = [(f"methods.{n}", m) for n, m in (metrics.get("methods") or {}).items()]
    for name in metrics.get("methods") or {}:
        if not is_known_method(name):
            problems.append(f"methods.{name}: not a known method")
    adapt = metrics.get("crossview_adapt")
    if adapt is not None:
        if not isinstance(adapt.get("rows"), int):
            problems.append("crossview_adapt.rows: missing or not int")
        keys = ("ratio", "residual_factors", "applied") if adapt.get("ratio") is not None else ()
        for k in keys:
            v = adapt.get(k)
            if not (isinstance(v, list) and len(v) == 3):
                problems.append(f"crossview_adapt.{k}: not three numbers")
    check = metrics.get("lag_check")
    if check is not None:
        entries += [("lag_check.fused_batch", check.get("fused_batch") or {})]
        for lag, e in (check.get("lags_s") or {}).items():
            entries += [(f"lag_check.lags_s.{lag}.{k}", e[k]) for k in e if isinstance(e[k], dict)]
    for where, m in entries:
        for k, sub in want.items():
            if set((m.get(k) or {}).keys()) != sub:
                problems.append(f"{where}.{k}: keys differ from {sorted(sub)}")
        extra = set(m) - set(want) - {"coverage_95", "consistency"}
        if extra:
            problems.append(f"{where}: unexpected keys {sorted(extra)}")
        if "consistency" in m:
            problems += _consistency_problems(where, m)
        for k in ("lateral_recall", "longitudinal_recall", "yaw_recall"):
            for v in (m.get(k) or {}).values():
                if v is not None and not 0.0 <= v <= 1.0:
                    problems.append(f"{where}.{k}: {v} outside [0, 1]")
    t = metrics.get("timing") or {}
    if set((t.get("isam2_step_ms") or {}).keys()) != {"p50", "p99"} or "batch_s" not in t:
        problems.append("timing: expected isam2_step_ms {p50, p99} and batch_s")
    return problems


def _consistency_problems(where_m: str, m: dict) -> list[str]:
    """Problems of one method's ``consistency`` block (and its agreement with coverage_95)."""
    c = m["consistency"]
    where = f"{where_m}.consistency"
    if not isinstance(c, dict):
        return [f"{where}: not an object"]
    problems = []
    if set(c) != CONSISTENCY_KEYS:
        problems.append(f"{where}: keys differ from {sorted(CONSISTENCY_KEYS)}")
    cov = c.get("coverage")
    want = {coverage_key(p) for p in COVERAGE_LEVELS}
    if not isinstance(cov, dict) or set(cov) != want:
        problems.append(f"{where}.coverage: keys differ from {sorted(want)}")
    else:
        for k, v in cov.items():
            if v is not None and not (isinstance(v, int | float) and 0.0 <= v <= 1.0):
                problems.append(f"{where}.coverage.{k}: {v} outside [0, 1]")
        if "coverage_95" in m and m["coverage_95"] != cov.get("95"):
            problems.append(f"{where}.coverage.95: differs from coverage_95")
    for k in ("nees_mean", "nees_median"):
        v = c.get(k)
        if v is not None and not (isinstance(v, int | float) and v >= 0.0):
            problems.append(f"{where}.{k}: {v} is not a non-negative number")
    n = c.get("frames")
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        problems.append(f"{where}.frames: {n} is not a frame count")
    return problems
