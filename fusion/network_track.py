"""The tracking loop with the network as its front end (``satfuse track --frontend network``).

iSAM2's prediction of each new frame centres the query patch given to the network
(:class:`fusion.frontend.NetworkFrontEnd`), and the network's result goes back into the
graph before the next frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sequences.frames import Datum
from sequences.kitti_raw import open_drive

from .config import load_fusion_config
from .feed import MeasurementFeed
from .frontend import NetworkFrontEnd, NetworkOptions
from .inputs import crossview_graph_cov, load_measurements
from .replay import OnlineOutputs
from .tracker import Tracker

__all__ = ["NetworkTrackResult", "track_with_network"]


@dataclass
class NetworkTrackResult:
    filter_poses: np.ndarray  # (N, 3) estimate of frame i once its cross-view result is in
    filter_cov: np.ndarray  # (N, 3, 3) world (x, y, yaw)
    priors: np.ndarray  # (N, 3) the patch centre and heading given to the network
    prior_sigma_m: np.ndarray  # (N,) the tracker's 1-sigma position uncertainty at the prior
    declined: list[tuple[int, str]]
    network_ms: np.ndarray
    step_ms: np.ndarray
    final_poses: np.ndarray | None = None  # (N, 3) estimate at the end of the drive
    #: the network's results handed to the graph: frame index, (K, 3) ENU pose of the drive's
    #: reference point, (K, 3, 3) covariance (east, north, yaw), (K,) score
    cv_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    cv_pose: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cv_cov: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    cv_score: np.ndarray = field(default_factory=lambda: np.zeros(0))
    drops: object = None  # the tracker's DropLog (results its gate refused)
    datum: Datum | None = None
    #: as :class:`fusion.replay.TrackResult`: fixed-lag estimates and the end-of-drive one
    lag_poses: dict = field(default_factory=dict)
    lag_cov: dict = field(default_factory=dict)
    final_cov: np.ndarray | None = None

    @property
    def filter_cov_xy(self) -> np.ndarray:
        return self.filter_cov[:, :2, :2]


def track_with_network(
    drive_path: Path,
    checkpoint: Path,
    *,
    sidecar_dir: Path | None = None,
    config: str = "default",
    progress: bool = True,
    max_prior_sigma_m: float = 10.0,
    max_prior_yaw_sigma_deg: float = 5.0,
    measurements=None,
    output_lags_s: tuple[float, ...] | None = None,
    network: NetworkOptions | None = None,
) -> NetworkTrackResult:
    """The tracking loop: iSAM2's prediction of each new frame (the previous estimate carried
    forward by odometry, with the GPS so far) sets the centre and heading of the patch given
    to the network; the network's result goes back into the graph before the next frame.

    A prediction too uncertain to centre a patch on (1-sigma beyond ``max_prior_sigma_m``
    or ``max_prior_yaw_sigma_deg``: the network was trained on +-20 m and +-10 deg) is not
    given to the network; the frame is declined with that reason. At the start of a drive
    this waits for GPS and odometry to fix the heading.

    ``measurements`` (``fusion.inputs.load_measurements`` without cross-view rows) replaces
    the GPS and odometry read from ``sidecar_dir``; ``output_lags_s`` as for
    :class:`fusion.tracker.Tracker`; ``network``: how the network runs
    (:class:`fusion.frontend.NetworkOptions`).
    """
    from tqdm import tqdm

    network = (network or NetworkOptions()).resolved()  # one line before the drive is read
    drive = open_drive(drive_path)
    cfg = load_fusion_config(config)
    m = measurements
    if m is None:
        m = load_measurements(drive_path, cfg, sidecar_dir=sidecar_dir, use_crossview=False)
    fe = NetworkFrontEnd(checkpoint, drive, network)
    datum = m.datum
    tr = Tracker(cfg, output_lags_s=output_lags_s)
    n = m.n_frames
    out = OnlineOutputs(tr, n)
    priors = np.zeros((n, 3))
    prior_sig = np.zeros(n)
    net_ms = np.full(n, np.nan)
    step_ms = np.zeros(n)
    declined: list[tuple[int, str]] = []
    rows: list[tuple[int, np.ndarray, np.ndarray, float]] = []
    feed = MeasurementFeed(tr, m)
    for i in tqdm(range(n), desc="track (network)", unit="frame", disable=not progress):
        feed.frame(i)
        step_ms[i] = tr.update()
        prior, cov = tr.estimate(i, covariance=True)
        priors[i] = prior
        prior_sig[i] = float(np.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0)))
        yaw_sig_deg = float(np.degrees(np.sqrt(max(cov[2, 2], 0.0))))
        if prior_sig[i] > max_prior_sigma_m or yaw_sig_deg > max_prior_yaw_sigma_deg:
            prep = f"prior too uncertain ({prior_sig[i]:.1f} m, {yaw_sig_deg:.1f} deg 1-sigma)"
        else:
            prep = fe.prepare(i, prior, datum)
        if isinstance(prep, str):
            declined.append((i, prep))
        else:
            t0 = time.perf_counter()
            r = fe.run([prep], datum)[0]
            net_ms[i] = 1000.0 * (time.perf_counter() - t0)
            if isinstance(r, str):
                declined.append((i, r))
            else:
                rows.append((i, r[0], r[1], r[2]))
                tr.add_crossview(m.t_s[i], r[0], crossview_graph_cov(r[1], cfg, r[0][2], r[2]))
                step_ms[i] += tr.update()
        out.frame(i)
    feed.finish()  # the GPS fixes after the last frame, then the final estimate
    tr.update(final=True)
    final, final_cov = out.finish()
    k = len(rows)
    return NetworkTrackResult(
        out.filt,
        out.fcov,
        priors,
        prior_sig,
        declined,
        net_ms,
        step_ms,
        final,
        np.array([r[0] for r in rows], int),
        np.array([r[1] for r in rows]).reshape(k, 3),
        np.array([r[2] for r in rows]).reshape(k, 3, 3),
        np.array([r[3] for r in rows]),
        tr.drops,
        datum,
        out.lag,
        out.lag_cov,
        final_cov,
    )
