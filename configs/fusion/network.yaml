# Fusion preset for the network front end (`satfuse demo`, `track --frontend network`): the
# default preset with the cross-view error correlation measured for the shipped network.
name: default
crossview:
  kernel: cauchy
  kernel_threshold: 2.5
  # The network's covariance is calibrated for 95 % coverage of heavy-tailed errors, so its
  # Gaussian core is much narrower than it claims; the Cauchy kernel handles the tail. The
  # core's variance factor (`satfuse crossview-stats`, core_variance_scale: median squared
  # Mahalanobis distance at chi-square's median), stage-7 weights, pooled over the 7 val drives
  # of data/ds10k (seen towns, 1296 rows, GPS-centred patches): 0.174; the 12 test2 drives
  # (unseen towns) give 0.165. With it their fused_batch median is 0.87 m against 1.16 m at
  # 1.0 (docs/fusion.md).
  cov_scale: 0.17
  min_score: 0.0
  # Measured on a calibration drive (demo preset, seed 1: another town than the demo's seed 0):
  # the network's lateral/longitudinal errors fall to 1/e of their autocorrelation after 8 and
  # 12 frames at 10 Hz (neighbouring frames see nearly the same scene), not the 0.5 s of the
  # simulated front end. The stage-6 weights on the same drive, rows within 5 m of the truth
  # (fusion.metrics.error_correlation_s): 2.0 s lateral, 0.9 s longitudinal; one figure serves
  # both axes here, and the along-track one, where GPS and the network disagree, is kept.
  # Stage 7 on the val drives above: 1.46 s lateral, 0.58 s longitudinal.
  error_correlation_s: 1.0
  frame_match_max_dt_s: 0.02
gps:
  kernel: huber
  kernel_threshold: 3.0
  default_sigma_m: 3.0
  attach_max_dt_s: 0.15
  max_speed_mps: 60.0
  dropout_gap_s: 3.0
  bias: {enabled: true, tau_s: 60.0, variance_fraction: 0.5}
# Wheel odometry is off by its tyre-radius error (about 1 %): the distance scale is
# calibrated from the estimated trajectory (fusion/calibration.py), after which the
# along-track sigma no longer has to cover it (measured on drive 0027 with the simulated
# wheel preset, scale 0.994: fused median 0.32 -> 0.26 m, online 0.49 -> 0.44 m).
odometry:
  sigma_long_m: [0.02, 0.05]
  sigma_lat_m: [0.01, 0.04]
  sigma_yaw_rad: [0.001, 0.003, 0.02]
  T_body_sensor: [0.0, 0.0, 0.0]
  scale_calibration:
    enabled: true
    window_m: 800.0
    settle_frames: 50
    sigma_long_m: [0.02, 0.02]
isam2:
  relinearize_threshold: 0.05
  relinearize_skip: 1
  partial_relinearization_check: true  # look for relinearization only where an update touches
  crossview_latency_frames: 0
