# Default fusion settings: robust Cauchy cross-view factors, Huber GPS with a Gauss-Markov
# bias (about a minute's correlation), odometry noise first sized for stereo visual odometry
# (generous for the simulated wheel odometry), with the scale calibration below.
name: default
crossview:
  kernel: cauchy
  kernel_threshold: 2.5
  cov_scale: 1.0
  min_score: 0.0
  error_correlation_s: 0.5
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
  factorization: auto  # QR until the heading is known to 5 deg, then Cholesky (docs/fusion.md)
  crossview_latency_frames: 0
