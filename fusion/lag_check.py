"""Whether an online answer is behind the data or behind the tracker: each lag's online
answer beside the batch solve of the data it had.

The online tracker's answer for frame ``i`` at lag ``L`` (``fused_isam2_lag<L>s``; lag 0
is ``fused_isam2``) uses the measurements received up to ``t_i + L``. The batch solve of
exactly those measurements under the same preset, read at frame ``i``, is what the model
can know of the frame by then: :func:`batch_so_far` computes it at every ``every``-th frame
(each sampled frame and lag is one batch solve, so it is opt-in: ``satfuse compare
--lag-check N``).

Where the online answer is near it (or better: the tracker's gate and start-up rules are
online only), the gap to ``fused_batch`` is the future data not seen yet, which no
tracker recovers; where it is well above it, the tracker (its gate, start-up,
relinearization or online scale calibration) loses accuracy the data hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sequences.errors import SatfuseError

from .config import FusionConfig
from .inputs import Measurements
from .metrics import lag_method_name, method_metrics
from .smoother import smooth


@dataclass
class BatchSoFar:
    """Per lag (s), the batch solve of the data up to each sampled frame's time plus the
    lag, read at that frame: poses ``(n, 3)`` and world covariances ``(n, 3, 3)``."""

    frames: np.ndarray  # (n,) sampled frame indices
    poses: dict[float, np.ndarray]  # NaN where the data so far do not fix the pose
    cov: dict[float, np.ndarray]


def online_method(lag_s: float) -> str:
    """The comparison's online method that answers at ``lag_s`` (0: the filtered one)."""
    return "fused_isam2" if lag_s == 0 else lag_method_name(lag_s)


def batch_so_far(
    m: Measurements,
    cfg: FusionConfig,
    lags_s: list[float],
    every: int,
    *,
    progress: bool = False,
) -> BatchSoFar:
    """The batch solve of the data so far at each lag of ``lags_s``, for every
    ``every``-th frame (from frame ``every``: frame 0 has no past)."""
    if every < 1:
        raise ValueError(f"every must be at least 1, got {every}")
    frames = np.arange(every, m.n_frames, every)
    lags = sorted({float(v) for v in lags_s})
    poses = {lag: np.full((frames.size, 3), np.nan) for lag in lags}
    cov = {lag: np.full((frames.size, 3, 3), np.nan) for lag in lags}
    from tqdm import tqdm

    with tqdm(
        total=frames.size * len(lags), desc="batch so far", unit="solve", disable=not progress
    ) as bar:
        for lag in lags:
            for k, i in enumerate(frames):
                try:
                    r = smooth(m.up_to(float(m.t_s[i]) + lag), cfg)
                except SatfuseError:
                    # At the start of a drive the data so far may not fix the pose (the heading
                    # before any cross-view row, within a GPS fix or two): nothing to compare.
                    bar.update()
                    continue
                poses[lag][k] = r.poses[i]
                cov[lag][k] = r.cov_world()[i]
                bar.update()
    return BatchSoFar(frames, poses, cov)


def lag_check_metrics(
    so_far: BatchSoFar,
    truth: np.ndarray,
    online: dict[str, tuple[np.ndarray, np.ndarray | None]],
) -> dict:
    """metrics.json's ``lag_check`` block: on the sampled frames, per lag, the online
    answer's metrics and those of the batch solve of the data so far, and
    ``fused_batch``'s on the same frames
    (``online[name] = (poses (N, 3), cov (N, 3, 3) or None)``, whole-drive arrays)."""
    f = so_far.frames
    out: dict = {"frames": int(f.size), "every": int(f[1] - f[0]) if f.size > 1 else None}

    def scored(name: str, keep: np.ndarray) -> dict:
        est, cov = online[name]
        g = f[keep]
        return method_metrics(est[g], truth[g], None if cov is None else cov[g])

    if "fused_batch" in online:
        out["fused_batch"] = scored("fused_batch", np.ones(f.size, bool))
    lags = {}
    for lag in sorted(so_far.poses):
        # The online answer on the frames the batch could solve, so both are scored alike.
        keep = np.isfinite(so_far.poses[lag]).all(axis=1)
        entry = {
            "frames": int(keep.sum()),
            "batch_so_far": method_metrics(
                so_far.poses[lag][keep], truth[f[keep]], so_far.cov[lag][keep]
            ),
        }
        name = online_method(lag)
        if name in online:
            entry["online"] = scored(name, keep)
            entry["online_method"] = name
            if "fused_batch" in online:
                entry["fused_batch"] = scored("fused_batch", keep)
        lags[f"{lag:g}"] = entry
    out["lags_s"] = lags
    return out


def lag_check_lines(block: dict) -> list[str]:
    """report.md's section of the check (median m / share inside the 95 % ellipse)."""

    def cell(e: dict | None) -> str:
        if e is None:
            return "-"
        med = e["position_error_m"]["median"]
        cov = e.get("coverage_95")
        return f"{med:.3f} / {cov:.3f}" if cov is not None else f"{med:.3f}"

    batch = block.get("fused_batch")
    lines = [
        "## Online answers against the batch solve of the data so far",
        "",
        f"On {block['frames']} sampled frames: each frame's online answer at a lag, beside the "
        "batch solve, under the same preset, of exactly the measurements received by then "
        "(the frame's time plus the lag): what the model can know of the frame by then. "
        "Frames where those data do not fix the pose yet are left out of both. Median "
        "position error m / share inside the 95 % ellipse"
        + (f"; fused_batch on the same frames: {cell(batch)}." if batch else "."),
        "",
        "| lag s | frames | online | batch of the data so far | online / so far "
        "| so far / fused_batch |",
        "|---|---|---|---|---|---|",
    ]
    for lag, e in block["lags_s"].items():
        on, bd, fb = e.get("online"), e["batch_so_far"], e.get("fused_batch")
        bd_med = bd["position_error_m"]["median"]
        r1 = f"{on['position_error_m']['median'] / bd_med:.2f}" if on and bd_med else "-"
        r2 = f"{bd_med / fb['position_error_m']['median']:.2f}" if fb else "-"
        lines.append(f"| {lag} | {e['frames']} | {cell(on)} | {cell(bd)} | {r1} | {r2} |")
    return lines + [""]
