"""The odometry's random-walk sigmas, sized to the error accumulated over windows of frames."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sequences.frames import between, wrap_angle

from ..config import FusionConfig
from .common import (
    AXES,
    MIN_ODOMETRY_WINDOWS,
    ODOMETRY_FLOOR,
    Drive,
    DriveSource,
    per_axis_dict,
    round_sig,
)


def _quad_terms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The terms ``(..., k(k+1)/2)`` of the symmetric product of ``a`` and ``b`` (..., k)
    against which :func:`_moment_terms` makes ``p^T M p`` linear."""
    k = a.shape[-1]
    out = [a[..., i] * b[..., i] for i in range(k)]
    out += [
        0.5 * (a[..., i] * b[..., j] + a[..., j] * b[..., i])
        for i in range(k)
        for j in range(i + 1, k)
    ]
    return np.stack(out, axis=-1)


def _moment_terms(M: np.ndarray) -> np.ndarray:
    """``m`` (..., k(k+1)/2) with ``p^T M p = m . _quad_terms(p, p)`` for symmetric M (..., k, k)."""
    k = M.shape[-1]
    out = [M[..., i, i] for i in range(k)]
    out += [2.0 * M[..., i, j] for i in range(k) for j in range(i + 1, k)]
    return np.stack(out, axis=-1)


def _fit_sigma_model(G: np.ndarray, h: np.ndarray, norm: np.ndarray, fixed: dict[int, float]):
    """Non-negative ``p`` (k,) minimising ``sum_j (p^T M_j p - y_j)^2`` over windows j.

    ``p^T M_j p`` is the random-walk model's variance of window j for per-interval sigmas
    ``p . x_i`` (``M_j = sum_i x_i x_i^T`` over the window); the cost is quadratic in the
    terms ``q = _quad_terms(p, p)``: ``q^T G q - 2 h^T q + const`` with ``G = sum_j m_j m_j^T``,
    ``h = sum_j m_j y_j``. Searched over directions of the free components (scaled by
    ``norm``, the RMS of each feature, so the grid is even) with the best length along each
    (closed form, or the real roots of the cubic when some components are held), refined.
    """
    k = norm.size
    free = [j for j in range(k) if j not in fixed]
    p0 = np.zeros(k)
    for j, v in fixed.items():
        p0[j] = v

    def best_on(U: np.ndarray):
        D = np.zeros((U.shape[0], k))
        D[:, free] = U / norm[free]
        q2 = _quad_terms(D, D)
        c4 = np.einsum("di,ij,dj->d", q2, G, q2)
        if not fixed:
            r = np.sqrt(np.maximum(q2 @ h, 0.0) / np.maximum(c4, 1e-300))
            cost = c4 * r**4 - 2.0 * (q2 @ h) * r**2
        else:
            q0 = _quad_terms(p0, p0)
            q1 = 2.0 * _quad_terms(np.broadcast_to(p0, D.shape), D)
            c3 = 2.0 * np.einsum("di,ij,dj->d", q1, G, q2)
            c2 = (
                np.einsum("di,ij,dj->d", q1, G, q1)
                + 2.0 * np.einsum("i,ij,dj->d", q0, G, q2)
                - 2.0 * q2 @ h
            )
            c1 = 2.0 * np.einsum("i,ij,dj->d", q0, G, q1) - 2.0 * q1 @ h
            r, cost = np.zeros(U.shape[0]), np.zeros(U.shape[0])
            for n in range(U.shape[0]):  # short loop: d cost / d r = 0 is a cubic
                poly = np.array([c4[n], c3[n], c2[n], c1[n], 0.0])
                roots = np.roots([4 * c4[n], 3 * c3[n], 2 * c2[n], c1[n]])
                cand = [0.0] + [float(x.real) for x in roots if abs(x.imag) < 1e-9 and x.real > 0]
                vals = np.polyval(poly, cand)
                r[n], cost[n] = cand[int(np.argmin(vals))], float(np.min(vals))
        i = int(np.argmin(cost))
        return i, p0 + r[i] * D[i]

    quarter = 0.5 * np.pi
    if len(free) == 1:
        return best_on(np.ones((1, 1)))[1]
    if len(free) == 2:
        phi = np.linspace(0.0, quarter, 721)
        for _ in range(2):
            i, p = best_on(np.column_stack([np.cos(phi), np.sin(phi)]))
            step = phi[1] - phi[0]
            phi = np.clip(np.linspace(phi[i] - step, phi[i] + step, 201), 0.0, quarter)
        return p
    th = ph = np.linspace(0.0, quarter, 91)
    for _ in range(3):
        T, P = np.meshgrid(th, ph, indexing="ij")
        U = np.column_stack(
            [np.cos(T).ravel(), (np.sin(T) * np.cos(P)).ravel(), (np.sin(T) * np.sin(P)).ravel()]
        )
        i, p = best_on(U)
        ti, pj = np.unravel_index(i, T.shape)
        dt, dp = th[1] - th[0], ph[1] - ph[0]
        th = np.clip(np.linspace(th[ti] - dt, th[ti] + dt, 41), 0.0, quarter)
        ph = np.clip(np.linspace(ph[pj] - dp, ph[pj] + dp, 41), 0.0, quarter)
    return p


def fit_odometry(drives: list[Drive], base: FusionConfig, windows: Sequence[int]):
    """Odometry figures: ``(updates of the odometry block or None, figures)``.

    The between factors treat per-interval errors as independent, while wheel odometry errs
    by a scale and a gyro bias that persist, so the sigmas are sized to the error
    accumulated over windows of frames rather than to one interval. The accumulated error is
    the sum over the window of each interval's body-frame error (the graph composes the
    intervals itself, so the yaw error's pull on the lateral position is not counted twice).
    Each window is one equation (its squared error against the model's variance for its own
    distances and turns), so the split between a, b and c comes from windows driven at
    different speeds and with different turns.
    """
    errs, feats, bridged = [], [], []
    for d in drives:
        m = d.m
        e = between(between(m.truth[:-1], m.truth[1:]), m.odo_T)
        e[:, 2] = wrap_angle(e[:, 2])
        dist = np.hypot(m.odo_T[:, 0], m.odo_T[:, 1])
        errs.append(e)
        feats.append(np.column_stack([np.ones_like(dist), dist, np.abs(m.odo_T[:, 2])]))
        bridged.append(np.asarray(m.odo_bridged, bool))
    # Per window size: the normal equations of each axis's fit, the mean squared error and
    # the mean moment matrix (for the table).
    G2, h2, G3, h3 = np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((6, 6)), np.zeros(6)
    rows = []
    for w in windows:
        sq, mom, n = np.zeros(3), np.zeros((3, 3)), 0
        for e, x, b in zip(errs, feats, bridged, strict=True):
            if e.shape[0] < w:
                continue
            ce = np.concatenate([np.zeros((1, 3)), np.cumsum(e, axis=0)])
            cx = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(x[:, :, None] * x[:, None, :], 0)])
            cb = np.concatenate([[0], np.cumsum(b)])
            ok = (cb[w:] - cb[:-w]) == 0
            y = (ce[w:] - ce[:-w])[ok] ** 2  # (J, 3)
            M = (cx[w:] - cx[:-w])[ok]  # (J, 3, 3)
            m2, m3 = _moment_terms(M[:, :2, :2]), _moment_terms(M)
            G2 += m2.T @ m2
            h2 += (m2.T @ y[:, :2]).T
            G3 += m3.T @ m3
            h3 += m3.T @ y[:, 2]
            sq += y.sum(0)
            mom += M.sum(0)
            n += y.shape[0]
        if n >= MIN_ODOMETRY_WINDOWS:
            rows.append((w, n, sq / n, mom / n))
    o = base.odometry
    note = None
    if o.scale_calibration.enabled and o.scale_calibration.sigma_long_m is not None:
        note = (
            "scale calibration is enabled in the base: the calibrated along-track sigma "
            f"scale_calibration.sigma_long_m {list(o.scale_calibration.sigma_long_m or [])} "
            "is kept from it (the drives are too short to fit the raw motions, so the "
            "calibrated ones are not fitted either)"
        )
    if len(rows) < 2:
        longest = max(e.shape[0] for e in errs)
        fig = {
            "source": f"base: drives too short for {MIN_ODOMETRY_WINDOWS} windows of two "
            f"sizes (longest {longest} intervals)"
        }
        if note:
            fig["scale_calibration"] = note
        return None, fig
    x = np.concatenate(feats)[~np.concatenate(bridged)]
    norm = np.sqrt(np.mean(x**2, axis=0))
    # The turn term is measurable only where turns vary apart from distance and count.
    coef, *_ = np.linalg.lstsq(x[:, :2], x[:, 2], rcond=None)
    var_t = float(np.var(x[:, 2]))
    unexplained = float(np.var(x[:, 2] - x[:, :2] @ coef) / var_t) if var_t > 0 else 0.0
    turn_rms = float(norm[2])
    c_resolved = unexplained >= 0.1 and turn_rms >= 1e-3
    p_long = _fit_sigma_model(G2, h2[0], norm[:2], {})
    p_lat = _fit_sigma_model(G2, h2[1], norm[:2], {})
    if c_resolved:
        p_yaw = _fit_sigma_model(G3, h3, norm, {})
        c_source = "fitted"
    else:
        p_yaw = _fit_sigma_model(G3, h3, norm, {2: float(o.sigma_yaw_rad[2])})
        c_source = (
            f"base: turns do not vary apart from distance (turn RMS {turn_rms:.2g} rad "
            f"per interval, {unexplained:.0%} of its variance not explained by distance)"
        )
    floored, fitted = [], []
    for axis, p, fl in zip(AXES, (p_long, p_lat, p_yaw), ODOMETRY_FLOOR, strict=True):
        p = np.maximum(p, 0.0)
        if p[0] < fl:
            p[0] = fl
            floored.append(axis)
        fitted.append([round_sig(v) for v in p])
    if not c_resolved:
        fitted[2][2] = float(o.sigma_yaw_rad[2])
    update = {"sigma_long_m": fitted[0], "sigma_lat_m": fitted[1], "sigma_yaw_rad": fitted[2]}
    pe = [np.array(fitted[0] + [0.0]), np.array(fitted[1] + [0.0]), np.array(fitted[2])]
    table = [
        {
            "frames": int(w),
            "windows": int(n),
            "observed_sigma": per_axis_dict(np.sqrt(sq)),
            "model_sigma": per_axis_dict([np.sqrt(p @ mom @ p) for p in pe]),
        }
        for w, n, sq, mom in rows
    ]
    figures = {
        "rule": "per axis, sigma_i = a + b d_i (+ c |turn_i| for yaw), a, b, c >= 0, d and "
        "turn from the odometry's own motion: least squares on variance, each overlapping "
        f"window of {[r[0] for r in rows]} frames within a drive (none over a bridged "
        "interval) one equation, its squared summed body-frame error against the random-walk "
        "variance sum_i sigma_i^2; unweighted, so the longest windows count most: where the "
        "error persists (scale, gyro bias) the model is right at the longest horizon and "
        "wider than observed below it",
        "intervals": int(x.shape[0]),
        "windows": table,
        "yaw_turn_term": {
            "source": c_source,
            "turn_rms_rad": turn_rms,
            "unexplained_by_distance": unexplained,
        },
        "floored": {
            "axes": floored,
            "rule": f"a at least {list(ODOMETRY_FLOOR)} (m, m, rad): "
            "a zero sigma would make a factor's information infinite",
        },
    }
    if o.error_model != "random_walk":
        figures["error_model"] = (
            f"the base's odometry.error_model is {o.error_model}: its "
            "gauss_markov block is kept from the base, only the "
            "between-factor sigmas are fitted"
        )
    return update, figures


def fit_calibrated_long(
    sources: Sequence[DriveSource], cfg: FusionConfig, windows: Sequence[int]
) -> tuple[list[float] | None, dict]:
    """The along-track sigma of the motions after the batch's scale calibration
    (``odometry.scale_calibration.sigma_long_m``): ``(a, b)`` of ``a + b d`` or None, and
    its figures. ``cfg`` is the preset as fitted so far (its cross-view, GPS and raw
    odometry figures). Each drive is read as that preset reads it, smoothed as the batch's
    first pass (Huber, no calibration), its odometry rescaled by
    :func:`fusion.calibration.batch_scale` of that answer, and the rescaled motions' error
    against the truth sized as :func:`fit_odometry` sizes the raw ones. How well the scale
    is calibrated depends on the drive: over a short one, with GPS metres off, the
    calibrated motions err about as much as the raw ones, and the fitted sigma says so."""
    from ..calibration import batch_scale, rescale_measurements
    from ..inputs import load_measurements
    from ..smoother import smooth

    o = cfg.odometry
    cal = o.scale_calibration
    off = o.model_copy(update={"scale_calibration": cal.model_copy(update={"enabled": False})})
    first = cfg.model_copy(
        update={"crossview": cfg.crossview.model_copy(update={"kernel": "huber"}), "odometry": off}
    )
    drives, scales = [], []
    for src in sources:
        m = load_measurements(
            src.drive, cfg, sidecar_dir=src.sidecars, crossview=src.crossview, vo=src.vo
        )
        scale = batch_scale(smooth(m, first, marginals=False).poses, m.odo_T, m.odo_bridged, cal)
        drives.append(Drive(src, rescale_measurements(m, scale, o)))
        measured = scale[~np.asarray(m.odo_bridged, bool)]
        scales.append(float(np.median(measured)) if measured.size else 1.0)
    update, fig = fit_odometry(drives, cfg.model_copy(update={"odometry": off}), windows)
    figures = {
        "rule": "the batch's calibration on each drive (its first pass: the fitted preset, "
        "Huber, no calibration; fusion.calibration.batch_scale), then sigma = a + b d on the "
        "calibrated motions' along-track error, as for the raw motions",
        "median_scale_per_drive": [round_sig(v) for v in scales],
    }
    if update is None:
        return None, {**figures, **fig}
    figures["windows"] = [
        {
            "frames": w["frames"],
            "observed_sigma_m": w["observed_sigma"]["longitudinal"],
            "model_sigma_m": w["model_sigma"]["longitudinal"],
        }
        for w in fig["windows"]
    ]
    return update["sigma_long_m"], figures
