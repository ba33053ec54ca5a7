"""What every noise fit shares: the per-axis order, the thresholds, the drives as loaded.

Axis order of every per-axis array: (longitudinal = x forward along the true heading,
lateral = y left, yaw), the order of a Pose2's tangent space.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sequences.errors import InputError

from ..config import FusionConfig
from ..inputs import Measurements, load_measurements

AXES = ("longitudinal", "lateral", "yaw")
#: A gross failure lies this many times beyond the core's 99.9 % bound (squared
#: Mahalanobis distance). The network's errors are a Gaussian core, a shoulder of rows a
#: few metres off that persists over a drive (a bias, not a failure), and failures spread
#: over the search range; on its val drives the squared distances have a gap between about
#: 50 and 1300 (80th and 90th percentiles) that a cut at the core's own bound falls short
#: of (it took 35 % of the rows, whole biased drives, as failures).
GROSS_FACTOR = 10.0
MAX_SCALE_ITERATIONS = 20
#: Powers of the claimed variance tried per axis (``crossview.cov_power``) and factors of the
#: claim's correlation coefficients (``crossview.claim_correlation``): grids, so the fit is
#: exact to the written digits and reproducible.
POWER_GRID = tuple(round(0.05 * k, 2) for k in range(21))
#: Powers of the inverse score tried per axis (``crossview.score_power``), with the claim's
#: power on :data:`POWER_GRID`.
SCORE_POWER_GRID = tuple(round(0.1 * k, 1) for k in range(31))
CORRELATION_GRID = tuple(round(0.05 * k, 2) for k in range(21))
KERNEL_QUANTILE = 0.95
MIN_CROSSVIEW_ROWS = 50  # non-failure rows per drive, for a correlation time
MIN_CORRELATION_LAGS = 2  # lags with at least one pair of rows, per drive
MAX_LAG_FRAMES = 200  # as fusion.metrics.crossview_error_stats
MIN_GPS_PAIRS = 20  # pairs of fixes a lag needs to enter the autocovariance fit
MIN_GPS_LAGS = 3
MAX_GPS_LAGS = 1200
GPS_BIAS_SHARE = (0.01, 0.96)  # bias share of the total variance; 0.96: split_sigma's floor
ODOMETRY_WINDOWS = (1, 5, 10, 20, 50)  # frames
MIN_ODOMETRY_WINDOWS = 20  # windows a size needs to enter the fit
ODOMETRY_FLOOR = (1e-3, 1e-3, 1e-4)  # least constant term a per axis (m, m, rad per interval)
SIGNIFICANT = 4  # significant digits of the written numbers


@dataclass(frozen=True)
class DriveSource:
    """One drive to fit on: its folder and, where they lie elsewhere, its sidecar folder,
    crossview.csv and visual-odometry pose file (as ``fusion.inputs.load_measurements``)."""

    drive: Path
    sidecars: Path | None = None
    crossview: Path | None = None
    vo: Path | None = None

    def describe(self) -> dict:
        return {k: (None if v is None else str(v)) for k, v in vars(self).items()}


# ----------------------------------------------------------------------------- small tools


def round_sig(x: float, digits: int = SIGNIFICANT) -> float:
    """``x`` rounded to ``digits`` significant digits, as a plain float."""
    x = float(x)
    return float(f"{x:.{digits}g}") if math.isfinite(x) else x


def plain_json(o):
    """Figures as plain JSON types: numpy scalars to Python, NaN/inf to None, tuples to lists."""
    if isinstance(o, dict):
        return {str(k): plain_json(v) for k, v in o.items()}
    if isinstance(o, list | tuple | np.ndarray):
        return [plain_json(v) for v in o]
    if isinstance(o, np.bool_ | bool):
        return bool(o)
    if isinstance(o, np.integer | int):
        return int(o)
    if isinstance(o, np.floating | float):
        f = float(o)
        return round_sig(f, 6) if math.isfinite(f) else None
    return o


def per_axis_dict(v) -> dict[str, float]:
    return {a: float(x) for a, x in zip(AXES, v, strict=True)}


_SHA256_CACHE: dict[tuple[str, int, int], str] = {}


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file, cached by (resolved path, mtime, size): a checkpoint is hashed
    once per process however often a preset is checked against it."""
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_mtime_ns, st.st_size)
    if key not in _SHA256_CACHE:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _SHA256_CACHE[key] = h.hexdigest()
    return _SHA256_CACHE[key]


# ----------------------------------------------------------------------------- loading


@dataclass
class Drive:
    source: DriveSource
    m: Measurements


def load_drives(sources: Sequence[DriveSource], base: FusionConfig) -> list[Drive]:
    """Each drive as the graph reads it, with the claimed covariances as claimed
    (``cov_scale`` and ``cov_power`` 1, no score term, the claimed shape, the floor still
    added) and the GPS sigmas as reported."""
    cv = base.crossview.model_copy(
        update={
            "cov_scale": 1.0,
            "cov_power": 1.0,
            "claim_correlation": 1.0,
            "score_power": 0.0,
            "score_ref": 1.0,
        }
    )
    gps = base.gps.model_copy(update={"sigma_scale": 1.0})
    cfg = base.model_copy(update={"crossview": cv, "gps": gps})
    out = []
    for src in sources:
        m = load_measurements(
            src.drive, cfg, sidecar_dir=src.sidecars, crossview=src.crossview, vo=src.vo
        )
        where = m.drive_path or src.drive
        if m.truth is None:
            raise InputError(
                where,
                "the drive has no ground truth (oxts/): noise figures are measured against it",
            )
        not_pd = sum(
            n
            for (s, why), n in m.drops.counts.items()
            if s == "crossview" and "not positive definite" in why
        )
        if not_pd:
            raise InputError(
                where,
                f"{not_pd} cross-view rows have a covariance that is not "
                "positive definite: the front end's claims cannot be measured",
            )
        if m.cv_frame.size == 0:
            raise InputError(
                where,
                "no cross-view rows (make crossview.csv with `satfuse "
                "localize` or `satfuse sensors --crossview PRESET`)",
            )
        out.append(Drive(src, m))
    return out
