"""The cross-view front end's figures: core variance scale, gross-failure share, kernel
threshold and error correlation times, per axis in the vehicle frame of the true pose."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sequences.errors import InputError
from sequences.frames import cov_world_to_body, lateral_longitudinal, wrap_angle

from ..config import AxisScale, FusionConfig
from ..inputs import crossview_graph_cov
from ..metrics import (
    CHI2_1DOF_MEDIAN,
    CHI2_3DOF_999,
    error_correlation_s,
    integrated_correlation_s,
)
from .common import (
    AXES,
    GROSS_FACTOR,
    KERNEL_QUANTILE,
    MAX_LAG_FRAMES,
    MAX_SCALE_ITERATIONS,
    MIN_CORRELATION_LAGS,
    MIN_CROSSVIEW_ROWS,
    Drive,
    per_axis_dict,
    round_sig,
)
from .crossview_bias import fit_offset


def _solve_scale(e2: np.ndarray, c: np.ndarray, floor: float) -> float:
    """The factor s with median(e2 / (s c + floor)) at chi-square's (1 dof) median: the
    variance the graph then uses (scaled claim plus the floor) fits the core of the errors.
    Bisection in log s (the median falls monotonically with s)."""
    lo, hi = math.log(1e-8), math.log(1e8)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if np.median(e2 / (math.exp(mid) * c + floor)) > CHI2_1DOF_MEDIAN:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def fit_crossview(
    drives: list[Drive], base: FusionConfig, correlation: str = "integrated", offset: bool = False
) -> tuple[dict, dict]:
    """Cross-view figures: ``(updates of the crossview block, figures)``. With ``offset``,
    the claim scale and correlation time come from the two-part fit with a slowly varying
    offset (:func:`fusion.noise_fit.crossview_bias.fit_offset`), which also gives
    ``crossview.bias``; gross failures and the kernel threshold are found as without it."""
    c = base.crossview
    floor = np.array([c.min_sigma_m, c.min_sigma_m, c.min_sigma_yaw_rad]) ** 2
    e_body, e_world, raw_world, raw_body, yaw_row, owner, t_row = [], [], [], [], [], [], []
    dt0 = None
    for k, d in enumerate(drives):
        m = d.m
        dt = float(np.median(np.diff(m.t_s)))
        if dt0 is None:
            dt0 = dt
        elif abs(dt - dt0) > 0.01 * dt0:
            raise InputError(
                m.drive_path,
                f"frame period {dt:.4g} s differs from the first "
                f"drive's {dt0:.4g} s: correlation times need one frame grid",
            )
        t = m.truth[m.cv_frame]
        lat, lon = lateral_longitudinal(m.cv_pose[:, :2], t)
        dyaw = wrap_angle(m.cv_pose[:, 2] - t[:, 2])
        e_body.append(np.column_stack([lon, lat, dyaw]))
        e_world.append(np.column_stack([m.cv_pose[:, :2] - t[:, :2], dyaw]))
        raw = m.cv_cov - np.diag(floor)  # as loaded: the claim (scale 1) plus the floor
        raw_world.append(raw)
        raw_body.append(cov_world_to_body(raw, t[:, 2]))
        yaw_row.append(m.cv_pose[:, 2])
        owner.append(np.full(m.cv_frame.size, k))
        t_row.append(m.t_s[m.cv_frame])
    e_body, e_world = np.concatenate(e_body), np.concatenate(e_world)
    raw_world, raw_body = np.concatenate(raw_world), np.concatenate(raw_body)
    yaw_row, owner, t_row = np.concatenate(yaw_row), np.concatenate(owner), np.concatenate(t_row)
    e2 = e_body**2
    diag = np.diagonal(raw_body, axis1=1, axis2=2)

    def scales(rows: np.ndarray) -> np.ndarray:
        return np.array([_solve_scale(e2[rows, a], diag[rows, a], floor[a]) for a in range(3)])

    def d2_under(s: np.ndarray) -> np.ndarray:
        cfg = base.model_copy(
            update={"crossview": c.model_copy(update={"cov_scale": AxisScale(**per_axis_dict(s))})}
        )
        cov = crossview_graph_cov(raw_world, cfg, yaw_row)
        return np.einsum("ni,nij,nj->n", e_world, np.linalg.inv(cov), e_world)

    # The median over all rows reads the core's 0.5 / (1 - f) quantile when a share f of
    # the rows are gross failures; re-taking it over the rows inside the gross bound, until
    # that set settles, measures the core itself. The bound is GROSS_FACTOR beyond the
    # core's 99.9 %: cut at the 99.9 % itself, this front end's persistent shoulder goes
    # too, and the core collapses (val drives: lateral scale 0.010 -> 0.0003, 72 % cut).
    bound = GROSS_FACTOR * CHI2_3DOF_999
    s_all = scales(np.ones(e2.shape[0], bool))
    s, core = s_all, np.ones(e2.shape[0], bool)
    iterations = 0
    while iterations < MAX_SCALE_ITERATIONS:
        iterations += 1
        new = d2_under(s) <= bound
        if np.array_equal(new, core) or new.sum() < 3:
            break
        core, s = new, scales(new)
        s_core = s
    # The graph's Gaussian takes the variance of the rows inside the gross bound, not the
    # core's median: the errors' spread differs from drive to drive (a drive's median
    # z^2 ranges over 0.1-4.5 times the pooled one on the val drives), and a fused
    # covariance is only as honest as the variance of what it averages. The kernel still
    # meets the gross failures. (On held-out drives the median core gave coverage
    # 0.84 on test2; the variance 0.92: docs/fusion.md.)
    s = np.array([np.mean(e2[core, a] / diag[core, a]) for a in range(3)])
    s = np.array([round_sig(x) for x in s])
    d2 = d2_under(s)
    fail = ~core
    corr_rows = core
    size_m = np.hypot(e_body[:, 0], e_body[:, 1])
    whitened = np.sqrt(d2[core])
    threshold = round_sig(np.quantile(whitened, KERNEL_QUANTILE)) if whitened.size else float("nan")

    # Correlation times on each drive's frame grid, failures and frames without a row NaN,
    # NaN padding between drives so no pair of rows spans two drives.
    grids, per_drive = [], []
    n_good_all = 0
    for k, d in enumerate(drives):
        m = d.m
        mine = owner == k
        good = mine & corr_rows
        g = np.full((3, m.n_frames + MAX_LAG_FRAMES + 1), np.nan)
        g[:, m.cv_frame[corr_rows[mine]]] = e_body[good].T
        n_good_all += int(good.sum())
        grids.append(g)
        per_drive.append(
            {
                "drive": str(d.source.drive),
                "rows": int(mine.sum()),
                "failure_share": float(fail[mine].mean()),
                "core_variance_scale": per_axis_dict(
                    [_solve_scale(e2[good, a], diag[good, a], floor[a]) for a in range(3)]
                ),
            }
        )
    grid = np.concatenate(grids, axis=1)
    # Pooled: a drive with few rows (frames whose patch left the map) still adds its pairs.
    ok = np.isfinite(grid[0])
    lags = sum(bool(np.any(ok[:-L] & ok[L:])) for L in range(1, MAX_LAG_FRAMES + 1))
    if n_good_all < MIN_CROSSVIEW_ROWS or lags < MIN_CORRELATION_LAGS:
        raise InputError(
            drives[0].m.drive_path
            if len(drives) == 1
            else Path(", ".join(str(d.source.drive) for d in drives)),
            f"{n_good_all} cross-view rows that are not "
            f"gross failures with pairs at {lags} lags: a correlation time needs at least "
            f"{MIN_CROSSVIEW_ROWS} rows and {MIN_CORRELATION_LAGS} lags over the drives",
        )
    tau_e = np.array([error_correlation_s(grid[a], dt0, MAX_LAG_FRAMES) for a in range(3)])
    tau_i = np.array([integrated_correlation_s(grid[a], dt0, MAX_LAG_FRAMES) for a in range(3)])
    tau = tau_i if correlation == "integrated" else tau_e
    capped = [a for a, x in zip(AXES, tau_e, strict=True) if x >= MAX_LAG_FRAMES * dt0 - 1e-9]
    tau = np.array([round_sig(x) for x in tau])

    update = {
        "cov_scale": per_axis_dict(s),
        "error_correlation_s": per_axis_dict(tau),
        "kernel_threshold": threshold,
    }
    if offset:
        off_update, off_fig = fit_offset(e_body[core], diag[core], floor, t_row[core], owner[core])
        update.update(off_update)
    figures = {
        "drives": len(drives),
        "rows": int(e2.shape[0]),
        "cov_scale": {
            "value": per_axis_dict(s),
            "rule": "per axis (vehicle frame of the true pose): s = mean(e^2 / C), C the "
            "claimed variance, over the rows that are not gross failures; those found with the "
            "core (s with median(e^2 / (s C + floor)) = 0.454936, chi-square 1 dof median), "
            "iterated until the set settles",
            "core": per_axis_dict([round_sig(x) for x in s_core]),
            "all_rows_core": per_axis_dict([round_sig(x) for x in s_all]),
            "iterations": iterations,
        },
        "gross_failures": {
            "rule": "3-dof squared Mahalanobis distance under the fitted covariance above "
            f"{GROSS_FACTOR:g} x {CHI2_3DOF_999:.2f} (ten times the core's chi-square 3 dof "
            "99.9 % bound)",
            "rows": int(fail.sum()),
            "share": float(fail.mean()),
            "median_m": float(np.median(size_m[fail])) if fail.any() else None,
        },
        "kernel_threshold": {
            "value": threshold,
            "rule": f"{KERNEL_QUANTILE:.0%} quantile of the whitened distance sqrt(d2) of the "
            "rows that are not gross failures (the fitted covariance)",
        },
        "error_correlation_s": {
            "value": per_axis_dict(tau),
            "rule": (
                "AR(1) time with the integrated autocorrelation time "
                "(fusion.metrics.integrated_correlation_s)"
                if correlation == "integrated"
                else "1/e time of the autocorrelation (fusion.metrics.error_correlation_s)"
            )
            + " of the signed errors of the rows that are not gross failures, on each "
            "drive's frame grid",
            "integrated_s": per_axis_dict([round_sig(x) for x in tau_i]),
            "e_folding_s": per_axis_dict([round_sig(x) for x in tau_e]),
            "frame_period_s": dt0,
            "rows": int(core.sum()),
            "e_folding_lower_bounds": capped,  # never fell to 1/e within MAX_LAG_FRAMES
        },
        "error_mean": per_axis_dict(e_body[core].mean(axis=0)),
        "position_error_median_m": float(np.median(size_m)),
        "per_drive": per_drive,
    }
    if offset:
        figures["offset"] = off_fig
    return update, figures
