"""Typed configuration of the fusion layer (presets in ``configs/fusion/``).

Every noise figure carries its unit in its name. Robust-kernel thresholds are in
whitened units (multiples of the factor's own sigma), as gtsam's m-estimators take them.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, Strict, model_validator

from sequences.config import StrictModel, load_config

Kernel = Literal["none", "huber", "cauchy"]
# YAML gives lists; tuples of fixed length are accepted from them (as sequences.config.Range).
Pair = Annotated[tuple[float, float], Strict(False)]
Triple = Annotated[tuple[float, float, float], Strict(False)]


class _PerAxis(StrictModel):
    """A figure per axis of a cross-view error, in the vehicle frame of the row's pose:
    along the track (x forward), across it (y left), and yaw."""

    longitudinal: float
    lateral: float
    yaw: float

    def body(self) -> np.ndarray:
        """``(3,)`` in the order of a Pose2's tangent space: (x forward, y left, yaw)."""
        return np.array([self.longitudinal, self.lateral, self.yaw], dtype=float)


class AxisScale(_PerAxis):
    """A positive factor per axis of a cross-view error."""

    longitudinal: float = Field(gt=0.0)
    lateral: float = Field(gt=0.0)
    yaw: float = Field(gt=0.0)


class AxisPower(_PerAxis):
    """A power per axis of a cross-view error's claimed variance, from 0 (the claim is not
    used: one variance for every row) to 1 (the variance proportional to the claim)."""

    longitudinal: float = Field(ge=0.0, le=1.0)
    lateral: float = Field(ge=0.0, le=1.0)
    yaw: float = Field(ge=0.0, le=1.0)


class AxisScorePower(_PerAxis):
    """A power per axis of the inverse of a cross-view row's score, from 0 (the score is not
    used) to 4."""

    longitudinal: float = Field(ge=0.0, le=4.0)
    lateral: float = Field(ge=0.0, le=4.0)
    yaw: float = Field(ge=0.0, le=4.0)


class AxisSeconds(_PerAxis):
    """A time (s, >= 0) per axis of a cross-view error."""

    longitudinal: float = Field(ge=0.0)
    lateral: float = Field(ge=0.0)
    yaw: float = Field(ge=0.0)


def per_axis(value: float | _PerAxis) -> np.ndarray:
    """A scalar or per-axis figure as ``(3,)`` (longitudinal, lateral, yaw)."""
    if isinstance(value, _PerAxis):
        return value.body()
    return np.full(3, float(value))


class CrossviewBiasConfig(StrictModel):
    """A slowly varying offset of the cross-view rows, in the vehicle frame of each row:
    ``z_k = X(i) (+) w_k (+) b_k``, ``w_k`` the row's error about the offset (its fitted,
    correlation-inflated covariance), ``b_k`` a first-order Gauss-Markov process per axis
    (longitudinal, lateral, yaw) with stationary sigmas ``sigma_*`` and correlation time
    ``tau_s``. Rows that err alike for seconds (a run of confident rows a metre or two off)
    then count as one offset and not as independent evidence (:func:`fusion.graph.build_graph`:
    one variable ``C(k)`` per row, built-in factors only)."""

    enabled: bool = False
    sigma_long_m: float = Field(1.0, gt=0.0)
    sigma_lat_m: float = Field(0.5, gt=0.0)
    sigma_yaw_rad: float = Field(0.02, gt=0.0)
    #: One correlation time, or one per axis (``{longitudinal, lateral, yaw}``).
    tau_s: Annotated[float, Field(gt=0.0)] | AxisScale = 10.0

    def sigma_body(self) -> np.ndarray:
        """Stationary sigmas ``(3,)`` (m, m, rad: longitudinal, lateral, yaw)."""
        return np.array([self.sigma_long_m, self.sigma_lat_m, self.sigma_yaw_rad])

    def tau_s_body(self) -> np.ndarray:
        """``tau_s`` per axis (longitudinal, lateral, yaw)."""
        return per_axis(self.tau_s)


class CrossviewAdaptConfig(StrictModel):
    """The reported covariance of the batch (``smooth``, fused_batch) at the drive's own
    cross-view noise level. After the solve, each axis's variance factor of the accepted
    rows is read from their residuals about the answer, ``median(r^2 / (R - P))`` over the
    chi-square (1 dof) median (``R`` the row's covariance, ``P`` the pose's marginal, both
    in the row's vehicle frame; :func:`fusion.adapt.residual_variance_factors`), divided by
    ``reference``, the same figure's median over the drives the preset was fitted on. The
    marginals are then taken with every row's covariance times that ratio where it is
    above 1 (:func:`fusion.adapt.widened`); the answer itself is the fitted model's. A
    drive whose rows err more than the fit drives' did gets wider ellipses; one whose rows
    look better keeps the fitted model's."""

    enabled: bool = False
    #: The residual variance factor per axis that the fit drives show under the preset
    #: (``satfuse fit-noise`` measures it): a ratio of 1 is a drive like them.
    reference: Annotated[float, Field(gt=0.0)] | AxisScale = 1.0
    #: Fewer accepted rows leave the covariance as it is: a median of so few correlated
    #: rows says too little of the drive.
    min_rows: int = Field(50, ge=3)

    def reference_body(self) -> np.ndarray:
        """``reference`` per axis (longitudinal, lateral, yaw)."""
        return per_axis(self.reference)


#: The score term of a cross-view row's variance takes ``score / score_ref`` within
#: [1 / SCORE_RATIO_CLIP, SCORE_RATIO_CLIP].
SCORE_RATIO_CLIP = 1000.0


class CrossviewConfig(StrictModel):
    """Unary pose factors from the single-frame cross-view front end (crossview.csv)."""

    kernel: Kernel = "cauchy"
    kernel_threshold: float = Field(2.5, gt=0.0)  # whitened units
    #: Multiplies the claimed covariance: one factor, or one per axis in the vehicle frame
    #: of the row (``{longitudinal, lateral, yaw}``; the covariance is turned into that
    #: frame, its rows and columns scaled by the square roots, and turned back).
    cov_scale: Annotated[float, Field(gt=0.0)] | AxisScale = 1.0
    #: How far each axis's variance follows the claim: the graph's variance of axis a is
    #: ``cov_scale_a * C_a ** cov_power_a`` (``C_a`` the claimed variance in m^2 or rad^2,
    #: so with a power below 1 ``cov_scale`` has the unit (m^2)^(1 - p)). 1: proportional
    #: to the claim (the plain scale); 0: one variance for every row (a claim that says
    #: nothing of that axis's error).
    cov_power: Annotated[float, Field(ge=0.0, le=1.0)] | AxisPower = 1.0
    #: Multiplies the claim's correlation coefficients between the axes (1: the claimed
    #: shape; 0: independent axes).
    claim_correlation: float = Field(1.0, ge=0.0, le=1.0)
    #: How far each axis's variance follows the row's score (the network's mean confidence
    #: over the cells it saw): the variance above is multiplied by
    #: ``(score / score_ref) ** -score_power_a``, the ratio clipped to
    #: [1 / SCORE_RATIO_CLIP, SCORE_RATIO_CLIP] (a row scored 0 is not infinitely
    #: uncertain, only very). 0: the score says nothing of that axis's error.
    score_power: Annotated[float, Field(ge=0.0, le=4.0)] | AxisScorePower = 0.0
    #: The score at which the score term is 1 (the fit's median score), so ``cov_scale``
    #: keeps its meaning: the variance of a typically scored row.
    score_ref: float = Field(1.0, gt=0.0, le=1.0)
    min_score: float = Field(0.0, ge=0.0, le=1.0)  # rows scored below are left out
    #: Correlation time of the front end's errors between neighbouring frames (s): frames
    #: that err alike are not independent evidence. One time, or one per axis in the
    #: vehicle frame (``{longitudinal, lateral, yaw}``). ``error_model`` says how it is
    #: used: ``inflate`` scales each axis of every row's covariance by that axis's AR(1)
    #: interior factor (1 + rho) / (1 - rho), rho = exp(-dt / tau) (the kernel threshold
    #: shrinks by the geometric mean of the position axes' square roots, so outliers are
    #: judged in about the same metres); ``ar1_chain`` builds the exact AR(1) chain per
    #: axis (end rows weighted more, pair factors on the change of error; the tracker
    #: then replaces the previous row's factor at every frame).
    error_correlation_s: Annotated[float, Field(ge=0.0)] | AxisSeconds = 0.5
    error_model: Literal["inflate", "ar1_chain"] = "inflate"
    #: A slowly varying offset on top of ``error_model`` (off: rows about the truth).
    bias: CrossviewBiasConfig = CrossviewBiasConfig()
    #: The batch's reported covariance at the drive's own cross-view noise level.
    adapt: CrossviewAdaptConfig = CrossviewAdaptConfig()
    frame_match_max_dt_s: float = Field(0.02, gt=0.0)  # a row's t must be this close to a frame
    #: Per-axis floor on the claimed standard deviations (m, m, rad): a front end that claims
    #: millimetres is never right to that degree, and a near-singular information matrix
    #: would dominate the whole graph.
    min_sigma_m: float = Field(0.05, gt=0.0)
    min_sigma_yaw_rad: float = Field(0.002, gt=0.0)

    @model_validator(mode="after")
    def _adapt_without_bias(self):
        if self.adapt.enabled and self.bias.enabled:
            raise ValueError(
                "crossview.adapt reads the rows' residuals about the answer, which with "
                "crossview.bias hold the offset too: enable one of them"
            )
        return self

    @model_validator(mode="after")
    def _bias_needs_inflate(self):
        if self.bias.enabled and self.error_model != "inflate":
            raise ValueError(
                "crossview.bias needs error_model: inflate (the offset chain links the rows; "
                "ar1_chain would link them twice)"
            )
        return self

    def cov_scale_body(self) -> np.ndarray:
        """``cov_scale`` per axis (longitudinal, lateral, yaw)."""
        return per_axis(self.cov_scale)

    def cov_power_body(self) -> np.ndarray:
        """``cov_power`` per axis (longitudinal, lateral, yaw)."""
        return per_axis(self.cov_power)

    def score_power_body(self) -> np.ndarray:
        """``score_power`` per axis (longitudinal, lateral, yaw)."""
        return per_axis(self.score_power)

    def correlation_s_body(self) -> np.ndarray:
        """``error_correlation_s`` per axis (longitudinal, lateral, yaw)."""
        return per_axis(self.error_correlation_s)


class GpsBiasConfig(StrictModel):
    """Time-correlated GPS error as a first-order Gauss-Markov bias per axis.

    ``b_{k+1} = phi_k b_k + w_k`` with ``phi_k = exp(-dt_k / tau_s)``; stationary sigma
    ``sigma_m``. ``sigma_m`` omitted: ``sqrt(variance_fraction)`` times each fix's
    reported sigma; the white part takes the rest of the reported variance.
    """

    enabled: bool = True
    tau_s: float = Field(60.0, gt=0.0)
    sigma_m: float | None = Field(None, gt=0.0)
    variance_fraction: float = Field(0.5, gt=0.0, lt=1.0)


class GpsConfig(StrictModel):
    kernel: Kernel = "huber"
    kernel_threshold: float = Field(3.0, gt=0.0)
    default_sigma_m: float = Field(3.0, gt=0.0)  # per axis, where gps.csv leaves sigma_h empty
    sigma_scale: float = Field(1.0, gt=0.0)
    #: A fix is attached to its nearest camera frame only within this time, and then shifted
    #: by the odometry-predicted motion between the frame and the fix (never snapped).
    attach_max_dt_s: float = Field(0.15, gt=0.0)
    #: Fixes implying a speed above this against both neighbours are jumps and left out.
    max_speed_mps: float = Field(60.0, gt=0.0)
    dropout_gap_s: float = Field(3.0, gt=0.0)  # gaps longer than this are reported
    bias: GpsBiasConfig = GpsBiasConfig()


class ScaleCalibrationConfig(StrictModel):
    """Adaptive calibration of the odometry's distance scale (:mod:`fusion.calibration`).

    The scale is the ratio of the distance travelled by the estimator's own trajectory
    (anchored by GPS and cross-view, never ground truth) to the odometry's distance over
    ``window_m`` of odometry. Offline: a window centred on each interval, from a first
    smoothing pass, then a second pass with the rescaled odometry. Online: a causal window
    ending ``settle_frames`` behind the newest frame (older estimates have been smoothed by
    the measurements that followed), applied to new odometry factors only.
    """

    enabled: bool = False
    window_m: float = Field(800.0, gt=0.0)
    min_distance_m: float = Field(100.0, gt=0.0)  # less odometry in the window: scale 1
    settle_frames: int = Field(50, ge=1)
    chord_frames: int = Field(5, ge=1)  # distances are taken as chords this many frames long
    min_chord_m: float = Field(0.5, gt=0.0)  # shorter chords (standing still) are left out
    update_every_frames: int = Field(10, ge=1)
    max_deviation: float = Field(0.05, gt=0.0, lt=0.5)  # |scale - 1| is clipped to this
    #: Along-track sigma (a m, b m/m) of calibrated motions: once the scale error is taken
    #: out, what remains grows more slowly with distance. None: ``sigma_long_m`` unchanged.
    sigma_long_m: Pair | None = None
    batch: bool = True  # two-pass calibration in the batch smoother
    online: bool = True  # causal calibration in the tracker


class OdometryGaussMarkovConfig(StrictModel):
    """The odometry's accumulated error as a first-order Gauss-Markov process
    (``odometry.error_model: gauss_markov``; :func:`fusion.graph.vo_chain`).

    A visual odometry whose map is globally consistent (ORB-SLAM2 with loop closing) does
    not drift like a random walk: its trajectory, once aligned rigidly with the world,
    stays within a bounded error that is correlated over a stretch of road. Modelled as
    ``e_{k+1} = phi_k e_k + w_k``, ``phi_k = exp(-d_k / correlation_m)`` over the distance
    ``d_k`` travelled, stationary sigma ``sigma_m`` (each position axis) and
    ``sigma_yaw_rad``. The present between factors are the chain's pair terms; the unary
    terms are absolute pose priors ``BetweenFactorPose2(A(j), X(i), V_i)`` on each frame
    against the odometry's own dead-reckoned pose ``V_i``, through one alignment
    variable ``A(j)`` (world <- odometry frame) per segment of ``alignment_segment_m`` of
    odometry (None: one rigid alignment for the whole drive), consecutive segments linked
    by a between factor of sigma ``alignment_link_m`` / ``alignment_link_rad``.
    """

    # Defaults: ORB-SLAM2 on KITTI 00 after one rigid fit to the OXTS truth (lateral /
    # longitudinal std 0.84 / 0.75 m, correlation 0.83 at 100 m and 0.37 at 300 m; yaw
    # 0.0094 rad, correlation 0.29 at 10 m). docs/fusion.md has what it gave.
    sigma_m: float = Field(0.8, gt=0.0)
    sigma_yaw_rad: float = Field(0.01, gt=0.0)
    correlation_m: float = Field(250.0, gt=0.0)
    correlation_yaw_m: float = Field(10.0, gt=0.0)
    alignment_segment_m: float | None = Field(None, gt=0.0)
    alignment_link_m: float = Field(0.5, gt=0.0)
    alignment_link_rad: float = Field(0.005, gt=0.0)


class OdometryConfig(StrictModel):
    """Between factors; per-interval sigma = a + b * distance (+ c * |turn| for yaw).

    ``sigma_long_m`` is the along-track sigma of uncalibrated motions (it has to cover the
    odometry's scale error); ``scale_calibration.sigma_long_m`` that of calibrated ones.
    """

    sigma_long_m: Pair = (0.02, 0.05)  # (a m, b m/m)
    sigma_lat_m: Pair = (0.01, 0.04)
    sigma_yaw_rad: Triple = (0.001, 0.003, 0.02)  # (a rad, b rad/m, c rad/rad)
    #: Pose of the odometry sensor in the vehicle frame (x forward m, y left m, yaw rad);
    #: visual odometry moves the camera, which sits ahead of the vehicle's reference point.
    T_body_sensor: Triple = (0.0, 0.0, 0.0)
    max_sample_gap_s: float = Field(0.5, gt=0.0)  # speed/yaw-rate gaps longer are dropouts
    #: Frame intervals without odometry are bridged by the neighbouring motion with this
    #: uncertainty per second, so the graph stays connected (counted and reported).
    bridge_sigma_mps: float = Field(3.0, gt=0.0)
    bridge_sigma_yaw_radps: float = Field(0.3, gt=0.0)
    scale_calibration: ScaleCalibrationConfig = ScaleCalibrationConfig()
    #: ``random_walk``: the between factors alone (the error of dead reckoning grows without
    #: bound). ``gauss_markov``: a bounded, time-correlated error about an aligned odometry
    #: trajectory (:class:`OdometryGaussMarkovConfig`), for a globally consistent VO.
    error_model: Literal["random_walk", "gauss_markov"] = "random_walk"
    gauss_markov: OdometryGaussMarkovConfig = OdometryGaussMarkovConfig()


class SolverConfig(StrictModel):
    """Levenberg-Marquardt's limits, and how the batch's marginal covariances are taken.

    ``marginals: kernel`` linearizes the robust cross-view factors with their kernel's weight
    at the answer (gtsam's default): a good row 1-2 sigma off then counts as 0.9-0.6 of a row,
    so the marginals are wider than the data warrant (drive 0027: normalised errors of 0.64 /
    0.73 sigma). ``inliers`` takes them conditioned on the kernel's decision: rows within
    ``inlier_chi2`` (Mahalanobis, squared, 3 dof, with the row's claimed covariance) of the
    answer count in full, the others not at all."""

    max_iterations: int = Field(100, ge=1)
    relative_error_tol: float = Field(1e-6, gt=0.0)
    absolute_error_tol: float = Field(1e-6, gt=0.0)
    marginals: Literal["kernel", "inliers"] = "inliers"
    inlier_chi2: float = Field(16.27, gt=0.0)  # 3 dof, 99.9 %: the online gate's figure


class CrossviewGateConfig(StrictModel):
    """The tracker's gate on cross-view rows (online only; the batch has its kernels and
    a good initial trajectory).

    Once the track is established (largest predicted position sigma at most
    ``established_sigma_m``), a row is tested against the predicted pose of its frame:
    Mahalanobis distance with the prediction's covariance plus the row's claimed one (3
    dof). Before that, a row must agree with a GPS fix (2 dof, the fix's sigma plus the
    row's claimed covariance): a single frame's guess is no reference. Rows that arrive
    before any fix in the first ``startup_gps_wait_s`` are left out; after that, without
    GPS, a row is taken once it agrees with the ``startup_consensus_rows - 1`` rows before
    it (moved along the odometry; same 2-dof test). After ``reopen_after_rejects``
    rejections in a row the gate lets one row through, so a track that went wrong can be
    pulled back.
    """

    enabled: bool = True
    chi2: float = Field(16.27, gt=0.0)  # 3 dof, 99.9 %
    startup_chi2: float = Field(13.82, gt=0.0)  # 2 dof, 99.9 %
    established_sigma_m: float = Field(5.0, gt=0.0)
    startup_gps_wait_s: float = Field(2.0, ge=0.0)
    gps_agreement_max_dt_s: float = Field(1.0, gt=0.0)
    startup_consensus_rows: int = Field(3, ge=1)
    #: Cross-view headings enter the graph only once the track's heading sigma (from GPS,
    #: odometry and the rows' positions) is within this; before, rows give their position.
    heading_sigma_deg: float = Field(5.0, gt=0.0)
    #: Whether the established gate adds the row's correlation-inflated covariance to the
    #: prediction's (True) or its fitted claim (False). One row's error spreads as its
    #: claim; inflation lets confidently wrong rows through (tests/test_fusion_tracker.py).
    inflate: bool = False
    #: Without GPS: or once this many consecutive rows agree in heading (moved along the
    #: odometry; 1 dof test at ``startup_chi2_1dof``).
    heading_consensus_rows: int = Field(5, ge=1)
    startup_chi2_1dof: float = Field(10.83, gt=0.0)  # 1 dof, 99.9 %
    reopen_after_rejects: int = Field(30, ge=1)


class Isam2Config(StrictModel):
    relinearize_threshold: float = Field(0.05, gt=0.0)
    relinearize_skip: int = Field(1, ge=1)
    #: gtsam's ``enablePartialRelinearizationCheck``: look for variables to relinearize only
    #: in the part of the Bayes tree the update touches, instead of scanning every variable
    #: of the drive at every update. The scan was most of the median update time (drive
    #: 0027, kitti_vo, one loaded run: p50 0.9 -> 0.17 ms, p99 5.5 -> 4.0 ms thread CPU;
    #: answers within 1 cm of the full check; fusion/bench_graph.py bench_isam2_variants).
    partial_relinearization_check: bool = True
    #: How iSAM2 eliminates. gtsam's Cholesky calls a clique indeterminate when the last
    #: two diagonal entries of its factor are 2^12 or more apart, which a young track
    #: reaches though its Hessian is positive definite: its heading known to pi (the first
    #: frame's weak prior) beside odometry that knows the turn between frames to 1e-4 rad
    #: (visual odometry). QR has no such test and is 1.3-2.8x slower per update. ``auto``:
    #: QR until the newest frame's heading sigma is within 5 deg, Cholesky from then on.
    factorization: Literal["auto", "qr", "cholesky"] = "auto"
    fixed_lag_s: float | None = Field(None, gt=0.0)  # None: full iSAM2
    #: Online outputs besides the filtered estimate (lag 0): each frame's estimate this many
    #: seconds after its time (``fused_isam2_lag<S>s`` in reports).
    output_lags_s: list[Annotated[float, Field(gt=0.0)]] = [2.0, 5.0]
    crossview_latency_frames: int = Field(0, ge=0)  # the network lags the camera this much
    crossview_gate: CrossviewGateConfig = CrossviewGateConfig()


class Provenance(StrictModel):
    """Where a preset's fitted numbers came from (written by ``satfuse fit-noise``)."""

    command: str
    date_utc: str
    satfuse_version: str
    base: str  # the preset whose other settings were kept
    checkpoint: str | None = None  # the front end the cross-view figures belong to
    checkpoint_sha256: str | None = None
    drives: list[str]
    #: The measured figures behind each fitted number (rows, failure share and size, ...).
    figures: dict[str, Any] = {}


class FusionConfig(StrictModel):
    name: str = "default"
    crossview: CrossviewConfig = CrossviewConfig()
    gps: GpsConfig = GpsConfig()
    odometry: OdometryConfig = OdometryConfig()
    solver: SolverConfig = SolverConfig()
    isam2: Isam2Config = Isam2Config()
    #: Absent in a hand-set preset; ``satfuse fit-noise`` writes it.
    provenance: Provenance | None = None


def load_fusion_config(name_or_path: str = "default") -> FusionConfig:
    """A preset of ``configs/fusion/`` by name, or a YAML file."""
    return load_config(name_or_path, FusionConfig, kind="fusion")
