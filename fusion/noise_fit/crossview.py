"""The cross-view front end's figures: core variance scale, gross-failure share, kernel
threshold and error correlation times, per axis in the vehicle frame of the true pose."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sequences.errors import InputError
from sequences.frames import cov_world_to_body, lateral_longitudinal, wrap_angle

from ..config import AxisPower, AxisScale, AxisScorePower, FusionConfig
from ..inputs import crossview_graph_cov, relative_score
from ..metrics import (
    CHI2_1DOF_MEDIAN,
    CHI2_3DOF_999,
    error_correlation_s,
    integrated_correlation_s,
)
from .common import (
    AXES,
    CORRELATION_GRID,
    GROSS_FACTOR,
    KERNEL_QUANTILE,
    MAX_LAG_FRAMES,
    MAX_SCALE_ITERATIONS,
    MIN_CORRELATION_LAGS,
    MIN_CROSSVIEW_ROWS,
    POWER_GRID,
    SCORE_POWER_GRID,
    Drive,
    per_axis_dict,
    round_sig,
)
from .crossview_bias import fit_offset


def _bisect_scale(e2, c, floor: float, statistic, target: float, reach: float) -> float:
    """The factor s in [1/reach, reach] with ``statistic(e2 / (s c + floor)) = target``
    (bisection in log s; the statistic falls monotonically with s)."""
    lo, hi = -math.log(reach), math.log(reach)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if statistic(e2 / (math.exp(mid) * c + floor)) > target:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


def _solve_scale(e2: np.ndarray, c: np.ndarray, floor: float) -> float:
    """The factor s with median(e2 / (s c + floor)) at chi-square's (1 dof) median: the
    variance the graph then uses (scaled claim plus the floor) fits the core of the errors."""
    return _bisect_scale(e2, c, floor, np.median, CHI2_1DOF_MEDIAN, 1e8)


#: Negative log likelihoods closer than this count as equal (grid ties).
NLL_TIE = 1e-6


def _variance_scale(e2: np.ndarray, c: np.ndarray, floor: float) -> float:
    """The factor s with mean(e2 / (s c + floor)) = 1."""
    return _bisect_scale(e2, c, floor, np.mean, 1.0, 1e12)


def _gaussian_nll(e2: np.ndarray, var: np.ndarray) -> float:
    return 0.5 * float(np.sum(np.log(var) + e2 / var))


def _best_on_grid(nll: dict[float, float], prefer: float = 1.0) -> float:
    """The grid point of least ``nll``; among points within :data:`NLL_TIE` of it, the one
    nearest ``prefer`` (claims that do not vary leave the power undetermined: the claim's
    own shape is kept)."""
    least = min(nll.values())
    return min((k for k, v in nll.items() if v <= least + NLL_TIE), key=lambda k: abs(k - prefer))


def _fit_power(
    e2: np.ndarray, c: np.ndarray, floor: float, rel_score: np.ndarray, score: bool
) -> tuple[tuple[float, float], dict]:
    """The power p of the claim (on :data:`POWER_GRID`) and q of the inverse relative score
    (on :data:`SCORE_POWER_GRID`; only 0 without ``score``) whose variance model
    ``s c^p rel_score^-q + floor``, s by the variance rule, gives the rows the highest
    Gaussian likelihood; and the negative log likelihood per ``(p, q)``. Among ties, the
    pair nearest the claim as it is (p 1, q 0)."""
    nll = {}
    for q in SCORE_POWER_GRID if score else (0.0,):
        sq = rel_score**-q
        for p in POWER_GRID:
            x = c**p * sq
            nll[(p, q)] = _gaussian_nll(e2, _variance_scale(e2, x, floor) * x + floor)
    least = min(nll.values())
    best = min(
        (k for k, v in nll.items() if v <= least + NLL_TIE),
        key=lambda k: abs(k[0] - 1.0) + abs(k[1]),
    )
    return best, nll


def _body_errors(m) -> np.ndarray:
    """``(K, 3)``: each cross-view row's error in the true vehicle frame (longitudinal,
    lateral, yaw)."""
    t = m.truth[m.cv_frame]
    lat, lon = lateral_longitudinal(m.cv_pose[:, :2], t)
    return np.column_stack([lon, lat, wrap_angle(m.cv_pose[:, 2] - t[:, 2])])


def fit_crossview(
    drives: list[Drive],
    base: FusionConfig,
    correlation: str = "integrated",
    offset: bool = False,
    claim_model: str = "power",
    score: bool = True,
) -> tuple[dict, dict]:
    """Cross-view figures: ``(updates of the crossview block, figures)``.

    ``claim_model``: ``power`` fits, per axis, how far the variance follows the claim
    (``cov_power``) and how much of the claim's correlation between axes holds
    (``claim_correlation``), both by the Gaussian likelihood of the rows that are not gross
    failures; ``scale`` keeps the claim's shape and fits the scale alone. With ``score``
    (and ``power``), each axis's variance also follows a power of the row's score
    (``score_power``, fitted with ``cov_power`` by the same likelihood; ``score_ref`` the
    median score of the rows). With ``offset``,
    the claim scale and correlation time come from the two-part fit with a slowly varying
    offset (:func:`fusion.noise_fit.crossview_bias.fit_offset`), which also gives
    ``crossview.bias``; gross failures and the kernel threshold are found as without it."""
    c = base.crossview
    floor = np.array([c.min_sigma_m, c.min_sigma_m, c.min_sigma_yaw_rad]) ** 2
    e_body, e_world, raw_world, raw_body, yaw_row, owner, t_row = [], [], [], [], [], [], []
    score_row = []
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
        e = _body_errors(m)
        e_body.append(e)
        e_world.append(np.column_stack([m.cv_pose[:, :2] - t[:, :2], e[:, 2]]))
        raw = m.cv_cov - np.diag(floor)  # as loaded: the claim (scale 1) plus the floor
        raw_world.append(raw)
        raw_body.append(cov_world_to_body(raw, t[:, 2]))
        yaw_row.append(m.cv_pose[:, 2])
        owner.append(np.full(m.cv_frame.size, k))
        t_row.append(m.t_s[m.cv_frame])
        score_row.append(m.cv_score)
    e_body, e_world = np.concatenate(e_body), np.concatenate(e_world)
    raw_world, raw_body = np.concatenate(raw_world), np.concatenate(raw_body)
    yaw_row, owner, t_row = np.concatenate(yaw_row), np.concatenate(owner), np.concatenate(t_row)
    score_row = np.concatenate(score_row)
    e2 = e_body**2
    diag = np.diagonal(raw_body, axis1=1, axis2=2)

    fit_power = claim_model == "power"
    fit_score = fit_power and score
    # The score's reference is the rows' median, so cov_scale stays the variance of a
    # typically scored row (positive: a median score of 0 would leave no reference).
    score_ref = round_sig(float(np.median(score_row))) if fit_score else 1.0
    if fit_score and not score_ref > 0.0:
        raise InputError(
            drives[0].m.drive_path,
            "the cross-view rows' median score is 0: a variance cannot follow the score "
            "(fit without it: --no-score-power)",
        )
    rel_score = relative_score(score_row, score_ref)

    def claim(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """``(N, 3)``: the part of each row's variance the claim and score give."""
        return diag**p * rel_score[:, None] ** -q

    def scales(rows: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        x = claim(p, q)
        return np.array([_solve_scale(e2[rows, a], x[rows, a], floor[a]) for a in range(3)])

    def powers(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[dict]]:
        """The claim's and the score's power per axis (1 and 0 with the claim model
        'scale') and, for the figures, the negative log likelihood per pair, on ``rows``."""
        fits = [
            _fit_power(e2[rows, a], diag[rows, a], floor[a], rel_score[rows], fit_score)
            for a in range(3)
        ]
        p = np.array([f[0][0] for f in fits]) if fit_power else np.ones(3)
        q = np.array([f[0][1] for f in fits]) if fit_power else np.zeros(3)
        return p, q, [f[1] for f in fits]

    def cov_under(s: np.ndarray, p: np.ndarray, q: np.ndarray, lam: float = 1.0) -> np.ndarray:
        update = {
            "cov_scale": AxisScale(**per_axis_dict(s)),
            "cov_power": AxisPower(**per_axis_dict(p)),
            "score_power": AxisScorePower(**per_axis_dict(q)),
            "score_ref": score_ref,
            "claim_correlation": lam,
        }
        cfg = base.model_copy(update={"crossview": c.model_copy(update=update)})
        return crossview_graph_cov(raw_world, cfg, yaw_row, score_row)

    def d2_under(s: np.ndarray, p: np.ndarray, q: np.ndarray, lam: float = 1.0) -> np.ndarray:
        cov = cov_under(s, p, q, lam)
        return np.einsum("ni,nij,nj->n", e_world, np.linalg.inv(cov), e_world)

    # The median over all rows reads the core's 0.5 / (1 - f) quantile when a share f of
    # the rows are gross failures; re-taking it over the rows inside the gross bound, until
    # that set settles, measures the core itself. The bound is GROSS_FACTOR beyond the
    # core's 99.9 %: cut at the 99.9 % itself, this front end's persistent shoulder goes
    # too, and the core collapses (val drives: lateral scale 0.010 -> 0.0003, 72 % cut).
    # The claim's power is fitted on all rows first, then re-fitted on each core (the
    # failures would pull it).
    bound = GROSS_FACTOR * CHI2_3DOF_999
    p, q, p_nll = powers(np.ones(e2.shape[0], bool))
    s_all = scales(np.ones(e2.shape[0], bool), p, q)
    s, core = s_all, np.ones(e2.shape[0], bool)
    s_core = s
    iterations = 0
    while iterations < MAX_SCALE_ITERATIONS:
        iterations += 1
        new = d2_under(s, p, q) <= bound
        if np.array_equal(new, core) or new.sum() < 3:
            break
        core = new
        p, q, p_nll = powers(core)
        s = s_core = scales(core, p, q)
    # The graph's Gaussian takes the variance of the rows inside the gross bound, not the
    # core's median: the errors' spread differs from drive to drive (a drive's median
    # z^2 ranges over 0.1-4.5 times the pooled one on the val drives), and a fused
    # covariance is only as honest as the variance of what it averages. The kernel still
    # meets the gross failures. (On held-out drives the median core gave coverage
    # 0.84 on test2; the variance 0.92: docs/fusion.md.)
    x_claim = claim(p, q)
    s = np.array([np.mean(e2[core, a] / x_claim[core, a]) for a in range(3)])
    s = np.array([round_sig(x) for x in s])
    # How much of the claim's correlation between the axes holds: the 3-dof Gaussian
    # likelihood of the core rows over CORRELATION_GRID (the claims' lateral-yaw coupling
    # comes from the solve's geometry and is stronger than the errors').
    lam_nll = {}
    for lam in CORRELATION_GRID if fit_power else (1.0,):
        cov = cov_under(s, p, q, lam)[core]
        d2_l = np.einsum("ni,nij,nj->n", e_world[core], np.linalg.inv(cov), e_world[core])
        lam_nll[lam] = 0.5 * float(np.sum(np.linalg.slogdet(cov)[1] + d2_l))
    lam = _best_on_grid(lam_nll)
    d2 = d2_under(s, p, q, lam)
    fail = ~core
    corr_rows = core
    size_m = np.hypot(e_body[:, 0], e_body[:, 1])
    whitened = np.sqrt(d2[core])
    threshold = round_sig(np.quantile(whitened, KERNEL_QUANTILE)) if whitened.size else float("nan")

    # The model is e = sqrt(s C^p + floor) w with w a unit AR(1): its correlation time is
    # w's, so the errors are divided by their modelled sigma first (on an axis with power 0,
    # by a constant: the signed errors' own correlation).
    w_body = e_body / np.sqrt(s * x_claim + floor)
    # Correlation times on each drive's frame grid, failures and frames without a row NaN,
    # NaN padding between drives so no pair of rows spans two drives.
    grids, per_drive = [], []
    n_good_all = 0
    for k, d in enumerate(drives):
        m = d.m
        mine = owner == k
        good = mine & corr_rows
        g = np.full((3, m.n_frames + MAX_LAG_FRAMES + 1), np.nan)
        g[:, m.cv_frame[corr_rows[mine]]] = w_body[good].T
        n_good_all += int(good.sum())
        grids.append(g)
        per_drive.append(
            {
                "drive": str(d.source.drive),
                "rows": int(mine.sum()),
                "failure_share": float(fail[mine].mean()),
                "core_variance_scale": per_axis_dict(
                    [_solve_scale(e2[good, a], x_claim[good, a], floor[a]) for a in range(3)]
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
        "cov_power": per_axis_dict(p),
        "score_power": per_axis_dict(q),
        "score_ref": score_ref,
        "claim_correlation": lam,
        "error_correlation_s": per_axis_dict(tau),
        "kernel_threshold": threshold,
    }
    if offset:
        off_update, off_fig = fit_offset(
            e_body[core], x_claim[core], floor, t_row[core], owner[core]
        )
        update.update(off_update)
    figures = {
        "drives": len(drives),
        "rows": int(e2.shape[0]),
        "cov_scale": {
            "value": per_axis_dict(s),
            "rule": "per axis (vehicle frame of the true pose): s = mean(e^2 / C^p), C the "
            "claimed variance and p cov_power, over the rows that are not gross failures; "
            "those found with the core (s with median(e^2 / (s C^p + floor)) = 0.454936, "
            "chi-square 1 dof median), iterated until the set settles",
            "core": per_axis_dict([round_sig(x) for x in s_core]),
            "all_rows_core": per_axis_dict([round_sig(x) for x in s_all]),
            "iterations": iterations,
        },
        "cov_power": {
            "value": per_axis_dict(p),
            "rule": (
                f"per axis, the power p in {POWER_GRID[0]:g}..{POWER_GRID[-1]:g} (step "
                f"{POWER_GRID[1] - POWER_GRID[0]:g}) of the claimed variance with the "
                "highest Gaussian likelihood of the rows that are not gross failures, "
                "variance s C^p r^-q + floor (r the row's score over score_ref, q "
                "score_power, fitted with p) with s from mean(e^2 / (s C^p r^-q + floor)) = 1"
                if fit_power
                else "1: the claim's shape kept (claim model 'scale')"
            ),
            "neg_log_likelihood": per_axis_dict(
                [x[(float(pa), float(qa))] for x, pa, qa in zip(p_nll, p, q, strict=True)]
            ),
            "neg_log_likelihood_at_1": per_axis_dict(
                [x[(1.0, float(qa))] for x, qa in zip(p_nll, q, strict=True)]
            ),
            "neg_log_likelihood_at_0": per_axis_dict(
                [x[(0.0, float(qa))] for x, qa in zip(p_nll, q, strict=True)]
            ),
        },
        "score_power": {
            "value": per_axis_dict(q),
            "score_ref": score_ref,
            "rule": (
                f"per axis, the power q in {SCORE_POWER_GRID[0]:g}..{SCORE_POWER_GRID[-1]:g} "
                f"(step {SCORE_POWER_GRID[1] - SCORE_POWER_GRID[0]:g}) of the inverse "
                "relative score r = score / score_ref, fitted with cov_power by the same "
                "likelihood; score_ref the rows' median score"
                if fit_score
                else "0: the score not used"
                + (" (claim model 'scale')" if not fit_power else " (--no-score-power)")
            ),
            "neg_log_likelihood_without_score": per_axis_dict(
                [min(v for (_, qq), v in x.items() if qq == 0.0) for x in p_nll]
            ),
            "score_quantiles": {
                str(k): float(np.quantile(score_row, k / 100)) for k in (5, 25, 50, 75, 95)
            },
        },
        "claim_correlation": {
            "value": lam,
            "rule": (
                "the factor on the claim's correlation coefficients between the axes, in "
                f"{CORRELATION_GRID[0]:g}..{CORRELATION_GRID[-1]:g}, with the highest 3-dof "
                "Gaussian likelihood of the rows that are not gross failures under the "
                "fitted scale and power"
                if fit_power
                else "1: the claim's shape kept (claim model 'scale')"
            ),
            "neg_log_likelihood": lam_nll.get(lam),
            "neg_log_likelihood_at_1": lam_nll.get(1.0),
            "neg_log_likelihood_at_0": lam_nll.get(0.0),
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
            + " of the signed errors divided by their modelled sigma sqrt(s C^p + floor), "
            "rows that are not gross failures, on each drive's frame grid",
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


def fit_adapt_reference(sources, cfg: FusionConfig) -> tuple[dict, dict]:
    """``crossview.adapt`` for the preset ``cfg`` as fitted so far: each fit drive read and
    batch-smoothed as the preset does, its residual variance factors
    (:func:`fusion.adapt.residual_variance_factors`) taken, and ``reference`` their median
    over the drives with at least ``min_rows`` accepted rows; ``(update, figures)``, the
    update disabled where no drive has that many. The figures set beside each drive's
    factors the same statistic of its errors against the truth, ``median(e^2 / R)`` over
    the chi-square median: what the residuals stand for."""
    from ..adapt import MIN_REDUNDANCY
    from ..inputs import load_measurements
    from ..smoother import smooth

    probe = cfg.model_copy(
        update={
            "crossview": cfg.crossview.model_copy(
                update={
                    "adapt": cfg.crossview.adapt.model_copy(
                        update={"enabled": True, "reference": 1.0}
                    )
                }
            )
        }
    )
    per_drive, factors = [], []
    for src in sources:
        m = load_measurements(
            src.drive, probe, sidecar_dir=src.sidecars, crossview=src.crossview, vo=src.vo
        )
        info = smooth(m, probe).info.get("crossview_adapt", {})
        row = {"drive": str(src.drive), "rows": info.get("rows", 0)}
        f = info.get("residual_factors")
        if f is not None:
            factors.append(f)
            row["residual_factors"] = per_axis_dict([round_sig(x) for x in f])
            yaw_true = m.truth[m.cv_frame, 2]
            e2 = _body_errors(m) ** 2
            R = np.diagonal(cov_world_to_body(m.cv_cov, yaw_true), axis1=1, axis2=2)
            row["truth_factors"] = per_axis_dict(
                [round_sig(x) for x in np.median(e2 / R, axis=0) / CHI2_1DOF_MEDIAN]
            )
        per_drive.append(row)
    rule = (
        "per axis, the median over the fit drives (those with at least min_rows accepted "
        "rows) of each drive's residual variance factor: median(r^2 / max(R - P, "
        f"{MIN_REDUNDANCY:g} R)) / {CHI2_1DOF_MEDIAN:g} over the rows the batch accepts, r "
        "the row's residual about the batch answer, R its covariance, P the pose's marginal, "
        "under the preset as fitted"
    )
    if not factors:
        return {"adapt": {"enabled": False}}, {"rule": rule, "per_drive": per_drive, "value": None}
    ref = [round_sig(x) for x in np.median(np.array(factors), axis=0)]
    update = {
        "adapt": {
            "enabled": True,
            "reference": per_axis_dict(ref),
            "min_rows": cfg.crossview.adapt.min_rows,
        }
    }
    return update, {"rule": rule, "value": per_axis_dict(ref), "per_drive": per_drive}
