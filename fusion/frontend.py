"""The network as the fusion's front end (:class:`NetworkFrontEnd`) and ``localize``.

This module and :mod:`fusion.network_track` (the tracking loop with the network) are the
ones of fusion/ that run the network; flownet (and torch) is imported lazily, inside the
functions that need it, so the graph code and the CLI start-up stay torch-free.

Poses. The network returns the *camera* pose relative to the query patch,
``T_prior_cam``; crossview.csv and the graphs carry the pose of the drive's reference
point (the OXTS unit, the frame of its ground truth), so every result is moved through
the camera rig: ``T_w_veh = T_w_prior * T_prior_cam * inverse(T_veh_cam)``, and its
covariance through the Jacobian of that composition.

Satellite sources (:mod:`sequences.satsource`, re-exported here): a drive's own mosaic
(synthetic towns), HighlyAccurate's per-frame KITTI tiles, or a map the user gives
(``satellite=``: a GeoTIFF orthophoto or an XYZ tile folder).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sequences.errors import InputError
from sequences.frames import (
    Datum,
    camera_to_vehicle,
    compose,
    geodetic_to_enu,
    poses_between_datums,
)
from sequences.inspect_drive import drive_datum
from sequences.kitti_raw import KittiDrive, open_drive
from sequences.patches import prepare_ground
from sequences.satsource import (  # the satellite sources' home; re-exported here
    MosaicSource,
    SatelliteSource,
    TileSource,
    open_map,
    satellite_source,
)
from sequences.sidecars import crossview_rows_from_enu, read_gps_csv, write_crossview_csv

from .config import load_fusion_config
from .inputs import load_measurements
from .replay import replay

__all__ = [
    "LOCALIZE_REVISION",
    "PRIOR_HEADINGS",
    "FrameInput",
    "LocalizeResult",
    "MosaicSource",
    "NetworkFrontEnd",
    "NetworkOptions",
    "SatelliteSource",
    "TileSource",
    "camera_to_vehicle",
    "declined_lines",
    "gps_heading_prior",
    "localize",
    "satellite_source",
]

# ----------------------------------------------------------------------------- rig


# ----------------------------------------------------------------------------- priors

#: Bumped when :func:`localize` changes what it writes for the same network and sidecars
#: (caches of its output key on it): 2 declines frames whose prior heading is unknown.
LOCALIZE_REVISION = 2


#: Where a query prior's heading comes from (``localize(prior_heading=)``,
#: ``satfuse localize --prior-heading``).
PRIOR_HEADINGS = ("causal", "smoothed")


def gps_heading_prior(
    drive_path: Path, sidecar_dir: Path | None, datum: Datum, heading: str = "causal"
):
    """The query prior of each frame: the GPS fix, interpolated to the frame time, and the
    heading of the GPS + odometry track: ``causal`` (the default) its iSAM2 filter, no
    future data, so the rows can feed an online tracker; ``smoothed`` its batch smoother
    over the whole drive, which knows the heading from the first frame (the filter needs
    the first seconds of motion), for offline use only: a row then depends on frames after
    its own. The position is the fix in both, so a row's error does not follow the
    smoother's.

    Returns ``(N, 3)`` poses in ENU about ``datum``, ``(N,)`` the heading's 1-sigma (rad; NaN
    where unknown: GPS course without odometry) and a short description.
    """
    if heading not in PRIOR_HEADINGS:
        raise ValueError(f"heading must be one of {PRIOR_HEADINGS}, got {heading!r}")
    drive = open_drive(drive_path)
    side = Path(sidecar_dir or drive.path)
    if not (side / "gps.csv").is_file():
        raise InputError(
            side / "gps.csv",
            "localize needs GPS fixes for its priors "
            "(satfuse sensors --drive DRIVE --gps consumer makes them)",
        )
    g = read_gps_csv(side / "gps.csv")
    enu = geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m, datum)
    t = drive.t_s
    x = np.interp(t, g.t_s, enu[:, 0])
    y = np.interp(t, g.t_s, enu[:, 1])
    if (side / "odometry.csv").is_file():
        cfg = load_fusion_config("default")
        m = load_measurements(drive_path, cfg, sidecar_dir=side, use_crossview=False)
        if heading == "smoothed":
            from .smoother import smooth  # gtsam, as replay

            r = smooth(m, cfg, use_crossview=False)
            yaw = r.poses[:, 2]
            yaw_sigma = np.sqrt(np.maximum(r.cov_body[:, 2, 2], 0.0))
            how = "GPS fix + heading of the GPS/odometry batch smoother (offline)"
        else:
            tr = replay(m, cfg, output_lags_s=())
            yaw = tr.filter_poses[:, 2]
            yaw_sigma = np.sqrt(np.maximum(tr.filter_cov[:, 2, 2], 0.0))
            how = "GPS fix + heading of the GPS/odometry iSAM2 track"
    else:
        # Course over ground between fixes at least 3 s apart: noisy, but needs no odometry.
        d = np.gradient(enu[:, :2], g.t_s, axis=0, edge_order=1)
        yaw_fix = np.arctan2(d[:, 1], d[:, 0])
        yaw = np.angle(
            np.interp(t, g.t_s, np.cos(yaw_fix)) + 1j * np.interp(t, g.t_s, np.sin(yaw_fix))
        )
        yaw_sigma = np.full(t.size, np.nan)
        how = "GPS fix + GPS course over ground (no odometry.csv)"
    return np.column_stack([x, y, yaw]), yaw_sigma, how


# ----------------------------------------------------------------------------- network


@dataclass
class FrameInput:
    ground: np.ndarray  # (3, H, W) float32 in [0, 1]
    K: np.ndarray
    satellite: np.ndarray  # (3, S, S) float32 in [0, 1]
    T_g_prior: np.ndarray  # prior in ENU about ``datum``, the satellite source's frame
    datum: Datum
    index: int = -1  # the drive's frame (a refinement stage re-cuts its patch)


def _chw_unit(img: np.ndarray) -> np.ndarray:
    """An 8-bit ``(H, W, 3)`` image as the network takes it: float32 ``(3, H, W)`` in [0, 1]."""
    return np.ascontiguousarray(img.transpose(2, 0, 1), np.float32) / 255.0


@dataclass(frozen=True)
class NetworkOptions:
    """How the network runs as a front end, besides its checkpoint and the drive: what
    :class:`NetworkFrontEnd`, :func:`localize` and the tracking loop
    (:func:`fusion.network_track.track_with_network`) take alike.

    ``threads``: torch's CPU threads (None: torch's default). ``refine``: a refinement
    checkpoint (flownet/two_stage.py) run on a patch re-cut at each first-stage estimate.
    ``tta="mirror"``: each frame and its mirror image averaged (flownet/tta.py; the
    checkpoint's single-pass calibration is kept). ``device`` (auto | cpu | cuda[:N], or a
    resolved ``torch.device``) and ``precision`` (fp32 | bf16 | fp16): flownet/device.py.
    ``satellite``: a GeoTIFF or an XYZ tile folder (``zoom``) instead of the drive's own
    imagery (:func:`sequences.satsource.satellite_source`)."""

    threads: int | None = None
    refine: Path | None = None
    tta: str = "none"
    device: Any = "auto"
    precision: str = "fp32"
    satellite: Path | None = None
    zoom: int | None = None

    def resolved(self) -> NetworkOptions:
        """The same options with ``device`` resolved (one clear line for a device or
        precision this machine lacks, before anything is read)."""
        from flownet.device import resolve

        return replace(self, device=resolve(self.device, self.precision))


class NetworkFrontEnd:
    """A loaded checkpoint with everything needed to turn a frame and a prior into a result."""

    def __init__(self, checkpoint: Path, drive: KittiDrive, options: NetworkOptions | None = None):
        """``options``: :class:`NetworkOptions` (default: the defaults)."""
        from flownet.device import resolve
        from flownet.inference import load_model
        from flownet.tta import check_tta

        o = options or NetworkOptions()
        threads, refine, tta, precision = o.threads, o.refine, o.tta, o.precision
        satellite, zoom = o.satellite, o.zoom
        # The cheap checks first, so bad input is reported before the model is loaded.
        device = resolve(o.device, precision)
        check_tta(tta, refining=refine is not None)
        for path in (checkpoint, refine):
            if path is not None and not Path(path).is_file():
                raise InputError(path, "checkpoint does not exist")
        if not drive.has_images:
            raise InputError(drive.path, "drive has no image_02 frames for the network")
        if drive.calib is None:
            raise InputError(drive.path, "no calib_cam_to_cam.txt beside the drive: K is unknown")
        user_map = None if satellite is None else open_map(satellite, zoom)
        # CheckpointError, DeviceError: one line
        self.model = load_model(checkpoint, threads=threads, device=device, precision=precision)
        cfg = self.model.cfg
        self.ground_wh = (int(cfg.ground_width_px), int(cfg.ground_height_px))
        self.sat_px = int(cfg.sat_size_px)
        self.m_per_px = float(cfg.m_per_px)
        self.drive = drive
        self.rig = drive.rig
        self.source = user_map or satellite_source(drive, self.m_per_px, zoom=zoom)
        self.refiner = None
        if refine is not None:
            from flownet.two_stage import load_refiner

            self.refiner = load_refiner(refine, self.model)
            self.fine_px = int(self.refiner.model.cfg.sat_size_px)
            self.fine_m_per_px = float(self.refiner.model.cfg.m_per_px)
            self.fine_source = user_map or satellite_source(drive, self.fine_m_per_px)
        if tta == "mirror":
            from flownet.tta import MirrorAveraged

            self.model = MirrorAveraged(self.model)

    def recut(self, f: FrameInput, T_prior_centre: np.ndarray) -> np.ndarray:
        """The refinement's patch of frame ``f`` centred on a pose in its prior's frame (black
        where it leaves the map: the first stage's patch was inside, this one is smaller)."""
        T_g = compose(f.T_g_prior, T_prior_centre)
        p = self.fine_source.patch(
            f.index, T_g, f.datum, self.fine_px, self.fine_m_per_px, partial=True
        )
        return _chw_unit(p.image)

    def prepare(self, i: int, T_w_prior: np.ndarray, datum: Datum) -> FrameInput | str:
        """Inputs of frame i around the prior (world ENU about ``datum``), or a decline reason."""
        p = self.source.patch(i, T_w_prior, datum, self.sat_px, self.m_per_px)
        if isinstance(p, str):
            return p
        ground, K = prepare_ground(self.drive.image(i), self.drive.calib, self.ground_wh)
        return FrameInput(
            _chw_unit(ground),
            K.astype(np.float32),
            _chw_unit(p.image),
            p.T_prior,
            p.datum,
            i,
        )

    def run(self, inputs: list[FrameInput], datum: Datum):
        """Batched network pass -> per frame ``(T_w_veh, cov_world, score)`` or a decline reason."""
        from flownet.inference import predict

        preds = predict(
            self.model,
            np.stack([f.ground for f in inputs]),
            np.stack([f.K for f in inputs]),
            np.full(len(inputs), self.rig.camera_height_m, np.float32),
            np.stack([f.satellite for f in inputs]),
            np.full(len(inputs), self.m_per_px),
            refiner=self.refiner,
            recut=lambda j, centre: self.recut(inputs[j], centre),
        )
        out = []
        for f, p in zip(inputs, preds, strict=True):
            if p.error is not None or p.T_prior_cam is None:
                out.append(f"degenerate weights ({p.error})")
                continue
            T_g_cam = compose(f.T_g_prior, p.T_prior_cam)
            T_g_veh, cov_g = camera_to_vehicle(
                T_g_cam, p.cov_world(float(f.T_g_prior[2])), self.rig.T_veh_cam
            )
            T_w_veh = poses_between_datums(T_g_veh, f.datum, datum)
            # The two datums' tangent planes differ by a rotation of well under a milliradian
            # across a town; the covariance is kept in the shared east/north axes.
            out.append((T_w_veh, cov_g, float(p.score)))
        return out


@dataclass
class LocalizeResult:
    rows_written: int
    declined: list[tuple[int, str]]
    prior_description: str
    seconds: float
    frames: int
    per_frame_ms: float = field(default=float("nan"))


def localize(
    drive_path: Path,
    checkpoint: Path,
    out_csv: Path,
    *,
    sidecar_dir: Path | None = None,
    batch_size: int = 8,
    progress: bool = True,
    max_frames: int | None = None,
    max_prior_yaw_sigma_deg: float = 5.0,
    network: NetworkOptions | None = None,
    prior_heading: str = "causal",
) -> LocalizeResult:
    """Run the network over every frame of a drive; write crossview.csv (atomically).
    ``network``: how it runs (:class:`NetworkOptions`: threads, a refinement stage,
    test-time augmentation, device and precision, a map file instead of the drive's own
    imagery).

    A frame whose prior heading is not yet established (1-sigma above
    ``max_prior_yaw_sigma_deg``, as in the tracking loop: the network was trained on
    +-10 deg) is declined: at the start of a drive the GPS/odometry track's heading can be
    wrong by any angle, and a patch turned that far gives a confident answer tens of metres
    and degrees off. ``prior_heading="smoothed"`` (:func:`gps_heading_prior`) takes the
    heading of the whole drive's GPS/odometry smoother instead, which is established from
    the first frame: rows for offline smoothing only."""
    from tqdm import tqdm

    network = (network or NetworkOptions()).resolved()  # one line before the drive is read
    drive = open_drive(drive_path)
    fe = NetworkFrontEnd(checkpoint, drive, network)
    datum = _drive_datum(drive, sidecar_dir)
    priors, yaw_sigma, how = gps_heading_prior(drive.path, sidecar_dir, datum, prior_heading)
    n = drive.n_frames if max_frames is None else min(drive.n_frames, int(max_frames))
    t_out, poses, covs, scores = [], [], [], []
    declined: list[tuple[int, str]] = []
    t0 = time.perf_counter()
    with tqdm(total=n, desc="localize", unit="frame", disable=not progress) as bar:
        batch: list[tuple[int, FrameInput]] = []

        def flush():
            if not batch:
                return
            for (i, _), r in zip(batch, fe.run([f for _, f in batch], datum), strict=True):
                if isinstance(r, str):
                    declined.append((i, r))
                else:
                    t_out.append(drive.t_s[i])
                    poses.append(r[0])
                    covs.append(r[1])
                    scores.append(r[2])
            bar.update(len(batch))
            batch.clear()

        for i in range(n):
            sig_deg = float(np.degrees(yaw_sigma[i]))
            if sig_deg > max_prior_yaw_sigma_deg:
                declined.append(
                    (i, f"prior heading not yet established ({sig_deg:.1f} deg 1-sigma)")
                )
                bar.update(1)
                continue
            prep = fe.prepare(i, priors[i], datum)
            if isinstance(prep, str):
                declined.append((i, prep))
                bar.update(1)
                continue
            batch.append((i, prep))
            if len(batch) >= batch_size:
                flush()
        flush()
    seconds = time.perf_counter() - t0
    rows = crossview_rows_from_enu(
        np.asarray(t_out),
        np.asarray(poses).reshape(-1, 3),
        np.asarray(covs).reshape(-1, 3, 3),
        np.asarray(scores),
        datum,
    )
    write_crossview_csv(out_csv, rows)
    declined.sort()
    return LocalizeResult(len(rows), declined, how, seconds, n, 1000.0 * seconds / max(n, 1))


def _drive_datum(drive: KittiDrive, sidecar_dir: Path | None) -> Datum:
    datum = drive_datum(drive, Path(sidecar_dir or drive.path))
    if datum is None:
        raise InputError(drive.path, "no ground truth and no gps.csv: no datum for the world frame")
    return datum


def declined_lines(declined: list[tuple[int, str]], shown: int = 10) -> list[str]:
    """The declined frames grouped by reason (its text before any parenthesised detail), one
    line each (for the CLI)."""
    reasons: dict[str, list[int]] = {}
    for i, why in declined:
        reasons.setdefault(why.split(" (")[0], []).append(i)
    out = []
    for why, frames in reasons.items():
        first = ", ".join(str(i) for i in frames[:shown]) + (" ..." if len(frames) > shown else "")
        out.append(f"{len(frames)} frames: {why} (frames {first})")
    return out
