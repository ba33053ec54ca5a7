"""Every method on the same measurements: trajectories, covariances, metrics, TUM files."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .baselines import crossview_only, gps_only, run_ekf
from .config import FusionConfig
from .inputs import Measurements
from .metrics import build_metrics, lag_method_name
from .outputs import write_method_files
from .replay import replay
from .smoother import smooth


@dataclass
class Comparison:
    """Per-method trajectories ``(N, 3)`` (NaN where a method has no estimate) and
    covariances ``(N, 3, 3)`` in the world frame (x, y, yaw; NaN in the yaw row and column
    where a method has no heading covariance, None where it has no covariance at all).

    The online methods are ``fused_isam2`` (the filtered estimate, lag 0),
    ``fused_isam2_lag<S>s`` (each frame as known S seconds later, for each of
    ``isam2.output_lags_s``) and ``fused_isam2_final`` (the end-of-drive trajectory).
    The offline methods (:data:`OFFLINE_METHODS`) may have had other cross-view rows than
    the online ones (``compare_methods(offline=)``)."""

    poses: dict[str, np.ndarray]
    cov: dict[str, np.ndarray | None]
    isam2_step_ms: np.ndarray
    batch_s: float
    ekf_ms_per_frame: float
    extra: dict = field(default_factory=dict)


#: The methods that see the whole drive before they answer: with ``offline=``
#: measurements they take its cross-view rows (rows that may depend on later frames, as
#: crossview_offline.csv's do); every other method takes the online rows.
OFFLINE_METHODS = ("crossview", "fused_batch", "ekf_rts")


def compare_methods(
    m: Measurements,
    cfg: FusionConfig,
    *,
    methods: tuple[str, ...] | None = None,
    progress: bool = False,
    lag_check_every: int | None = None,
    offline: Measurements | None = None,
) -> Comparison:
    """Run the methods that the measurements allow (GPS methods need fixes, and so on);
    ``fused_isam2`` brings its fixed-lag and end-of-drive outputs with it. With
    ``lag_check_every``, also the batch solve of the data each online lag had, at every
    that many frames (:mod:`fusion.lag_check`, in ``extra["lag_check"]``). ``offline``: the
    same drive with the cross-view rows of the offline methods (:data:`OFFLINE_METHODS`);
    the online methods and the lag check keep ``m``'s."""
    mo = m if offline is None else offline
    have_gps, have_cv = m.gps_t.size > 0, m.cv_frame.size > 0 or mo.cv_frame.size > 0
    want = set(
        methods
        or ("gps", "crossview", "gps_odometry", "fused_batch", "fused_isam2", "ekf", "ekf_rts")
    )
    poses: dict[str, np.ndarray] = {}
    cov: dict[str, np.ndarray | None] = {}
    steps, batch_s, ekf_ms = np.zeros(0), float("nan"), float("nan")
    extra: dict = {}
    from tqdm import tqdm

    with tqdm(total=len(want), desc="methods", unit="method", disable=not progress) as bar:
        if "gps" in want and have_gps:
            poses["gps"], cov["gps"] = gps_only(m)
            bar.update()
        if "crossview" in want and mo.cv_frame.size:
            poses["crossview"], cov["crossview"] = crossview_only(mo)
            bar.update()
        if "gps_odometry" in want and have_gps:
            r = smooth(m, cfg, use_crossview=False)
            poses["gps_odometry"], cov["gps_odometry"] = r.poses, r.cov_world()
            bar.update()
        if "fused_batch" in want:
            r = smooth(mo, cfg)
            poses["fused_batch"], cov["fused_batch"] = r.poses, r.cov_world()
            batch_s = r.optimize_s
            if "odometry_scale" in r.info:
                extra["batch_odometry_scale"] = r.info["odometry_scale"]
            if "crossview_adapt" in r.info:
                extra["batch_crossview_adapt"] = r.info["crossview_adapt"]
            extra["batch_marginals_s"] = r.marginals_s
            extra["batch_iterations"] = r.iterations
            bar.update()
        if "fused_isam2" in want:
            tr = replay(m, cfg)
            poses["fused_isam2"], cov["fused_isam2"] = tr.filter_poses, tr.filter_cov
            for lag in sorted(tr.lag_poses):
                name = lag_method_name(lag)
                poses[name], cov[name] = tr.lag_poses[lag], tr.lag_cov[lag]
            poses["fused_isam2_final"], cov["fused_isam2_final"] = tr.final_poses, tr.final_cov
            extra["isam2_readout_ms"] = tr.readout_ms
            extra["isam2_drops"] = tr.drops
            if tr.odometry_scale:
                extra["isam2_odometry_scale"] = tr.odometry_scale[-1][1]
            steps = tr.step_ms
            bar.update()
        if ("ekf" in want or "ekf_rts" in want) and (have_gps or have_cv):
            e = run_ekf(m, cfg)
            if "ekf" in want:
                poses["ekf"], cov["ekf"] = e.filter_poses, e.filter_cov
            if "ekf_rts" in want:
                # The RTS pass smooths a forward pass over the offline rows where they differ.
                eo = e if mo is m else run_ekf(mo, cfg)
                poses["ekf_rts"], cov["ekf_rts"] = eo.smooth_poses, eo.smooth_cov
            ekf_ms = e.per_frame_ms
            extra["ekf_rejected_crossview"] = e.rejected_crossview
            bar.update(2)
        if mo is not m:
            extra["offline_crossview_rows"] = int(mo.cv_frame.size)
    if lag_check_every is not None:
        from .lag_check import batch_so_far

        lags = [0.0, *cfg.isam2.output_lags_s]
        extra["lag_check"] = batch_so_far(m, cfg, lags, lag_check_every, progress=progress)
    return Comparison(poses, cov, steps, batch_s, ekf_ms, extra)


def comparison_metrics(m: Measurements, comp: Comparison) -> dict:
    if m.truth is None:
        from sequences.errors import SatfuseError

        raise SatfuseError(f"drive {m.name} has no ground truth: accuracy cannot be measured")
    methods = {k: (comp.poses[k], comp.cov.get(k)) for k in comp.poses}
    out = build_metrics(m.name, m.truth, methods, comp.isam2_step_ms, comp.batch_s, m.datum)
    if "lag_check" in comp.extra:
        from .lag_check import lag_check_metrics

        out["lag_check"] = lag_check_metrics(comp.extra["lag_check"], m.truth, methods)
    if "batch_crossview_adapt" in comp.extra:
        out["crossview_adapt"] = comp.extra["batch_crossview_adapt"]
    return out


def write_tum_files(out_dir: Path, m: Measurements, comp: Comparison) -> list[Path]:
    """One TUM file per method and, beside it, its per-frame covariance
    (``<method>.cov.csv``, :func:`fusion.outputs.write_method_files`: the covariance the
    metrics scored), plus the truth's TUM file."""
    from sequences.tum import write_tum

    paths = write_method_files(out_dir, m.t_s, comp.poses, comp.cov, m.datum)
    if m.truth is not None:
        path = out_dir / "ground_truth.tum"
        write_tum(path, m.t_s, m.truth, m.datum)
        paths.append(path)
    return paths
