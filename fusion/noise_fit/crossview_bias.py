"""The cross-view errors as two parts per axis (``fit-noise`` with the cross-view offset):
one that scales with the row's claim, one that does not and varies slowly.

Per axis a (longitudinal, lateral, yaw in the vehicle frame of the true pose) the signed
errors ``e_k`` of the rows that are not gross failures are modelled as

    e_k = sqrt(s c_k + f) w_k + b_k

``c_k`` the row's claimed variance, ``f`` the preset's floor, ``w`` a unit AR(1) of time
``tau_w`` (what ``error_model: inflate`` covers), ``b`` a first-order Gauss-Markov offset of
stationary sigma ``sigma_b`` and time ``tau_b`` (``crossview.bias``). The four numbers are
the maximum of the Gaussian likelihood of the rows (stretches of one drive up to
:data:`WINDOW_S` long as blocks). Beside them the figures give the likelihood without the
offset, so how much the offset explains is on record.
"""

from __future__ import annotations

import math

import numpy as np

from .common import AXES, per_axis_dict, round_sig

#: Rows of one drive farther apart than this are fitted as separate stretches: the
#: likelihood of a stretch is a dense Gaussian (its covariance of every pair of rows), and
#: 20 s is the longest lag the correlation fit looks at (MAX_LAG_FRAMES at 10 Hz).
WINDOW_S = 20.0
#: Least claim scale written: below it the claim adds nothing to the floor, and that axis
#: takes no AR(1) inflation (its error is all offset).
SCALE_MIN = 1e-4
#: Bounds of the search (log space): scale, times (s), offset sigma in units of the
#: axis's error spread.
SCALE_BOUNDS = (1e-6, 1e2)
TAU_BOUNDS_S = (0.02, 200.0)
SIGMA_BOUNDS = (1e-4, 10.0)
#: Starting offset times (s): the likelihood has a local optimum on either side of the
#: claim part's own correlation time.
TAU_STARTS_S = (0.5, 2.0, 8.0)


def _blocks(t_s: np.ndarray, owner: np.ndarray) -> list[np.ndarray]:
    """Row indices per stretch: one drive (``owner``) cut where a stretch would pass
    :data:`WINDOW_S`."""
    out = []
    for k in np.unique(owner):
        idx = np.flatnonzero(owner == k)
        idx = idx[np.argsort(t_s[idx], kind="stable")]
        start = 0
        for j in range(1, idx.size + 1):
            if j == idx.size or t_s[idx[j]] - t_s[idx[start]] > WINDOW_S:
                out.append(idx[start:j])
                start = j
    return out


def _nll(theta, x, c, floor, t_s, blocks, with_offset: bool) -> float:
    """Negative log likelihood (without the constant) of one axis's errors ``x``."""
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    s, tau_w = math.exp(theta[0]), math.exp(theta[1])
    s_b, tau_b = (math.exp(theta[2]), math.exp(theta[3])) if with_offset else (0.0, 1.0)
    total = 0.0
    for idx in blocks:
        v = np.sqrt(s * c[idx] + floor)
        dt = np.abs(t_s[idx, None] - t_s[None, idx])
        S = np.outer(v, v) * np.exp(-dt / tau_w) + s_b**2 * np.exp(-dt / tau_b)
        S[np.diag_indices_from(S)] *= 1.0 + 1e-9
        try:
            cf = cho_factor(S, lower=True, check_finite=False)
        except LinAlgError:
            return 1e300
        total += float(np.sum(np.log(np.diag(cf[0])))) + 0.5 * float(x[idx] @ cho_solve(cf, x[idx]))
    return total


def _minimize(fun, starts, bounds):
    from scipy.optimize import minimize

    best = None
    for x0 in starts:
        r = minimize(fun, np.log(x0), method="L-BFGS-B", bounds=np.log(np.asarray(bounds)))
        if best is None or r.fun < best.fun:
            best = r
    return best


def fit_offset(
    e_body: np.ndarray,
    claimed_var: np.ndarray,
    floor: np.ndarray,
    t_s: np.ndarray,
    owner: np.ndarray,
) -> tuple[dict, dict]:
    """Claim scale, AR(1) time, offset sigma and offset time per axis from the rows that are
    not gross failures (``e_body``, ``claimed_var`` ``(K, 3)``; ``t_s``, ``owner`` (drive
    index) ``(K,)``). Returns ``(updates of the crossview block, figures)``."""
    blocks = _blocks(np.asarray(t_s, float), np.asarray(owner))
    scale, tau_w, sigma_b, tau_b, nll_with, nll_without = [], [], [], [], [], []
    for a in range(3):
        x, c = e_body[:, a], claimed_var[:, a]
        spread = float(np.std(x)) or 1.0
        args = (x, c, float(floor[a]), t_s, blocks)
        s0 = float(np.mean(x**2 / c))
        plain = _minimize(
            lambda th, args=args: _nll(th, *args, with_offset=False),
            [(s0, 1.0)],
            [SCALE_BOUNDS, TAU_BOUNDS_S],
        )
        two = _minimize(
            lambda th, args=args: _nll(th, *args, with_offset=True),
            [(0.5 * s0, 1.0, 0.5 * spread, tau) for tau in TAU_STARTS_S],
            [SCALE_BOUNDS, TAU_BOUNDS_S, tuple(spread * np.array(SIGMA_BOUNDS)), TAU_BOUNDS_S],
        )
        p = np.exp(two.x)
        on = p[0] >= SCALE_MIN
        scale.append(round_sig(max(p[0], SCALE_MIN)))
        tau_w.append(round_sig(p[1]) if on else 0.0)
        sigma_b.append(round_sig(p[2]))
        tau_b.append(round_sig(p[3]))
        nll_with.append(float(two.fun))
        nll_without.append(float(plain.fun))
    update = {
        "cov_scale": per_axis_dict(scale),
        "error_correlation_s": per_axis_dict(tau_w),
        "bias": {
            "enabled": True,
            "sigma_long_m": sigma_b[0],
            "sigma_lat_m": sigma_b[1],
            "sigma_yaw_rad": sigma_b[2],
            "tau_s": per_axis_dict(tau_b),
        },
    }
    figures = {
        "rule": "per axis, maximum likelihood of e = sqrt(s C + floor) w + b over the rows "
        "that are not gross failures (stretches of one drive up to "
        f"{WINDOW_S:g} s as Gaussian blocks): C the claimed variance, w a unit AR(1) of time "
        "tau_w (error_correlation_s), b a Gauss-Markov offset (bias.sigma_*, bias.tau_s); "
        f"a scale below {SCALE_MIN:g} is written as {SCALE_MIN:g} with no AR(1) time",
        "cov_scale": per_axis_dict(scale),
        "error_correlation_s": per_axis_dict(tau_w),
        "offset_sigma": per_axis_dict(sigma_b),
        "offset_tau_s": per_axis_dict(tau_b),
        "neg_log_likelihood": per_axis_dict(nll_with),
        "neg_log_likelihood_without_offset": per_axis_dict(nll_without),
        "blocks": len(blocks),
        "axes": list(AXES),
    }
    return update, figures
