# Fusion preset 'network': its sensor noise models fitted by `satfuse fit-noise` on 7 drive(s) with ground truth; every other setting from the preset 'default'.
# Made by: satfuse fit-noise --drive data/ds10k/raw_data/2026_05_04/2026_05_04_drive_0003_sync data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync --sidecars data/ds10k/side/2026_05_04_drive_0003_sync data/ds10k/side/2026_05_05_drive_0003_sync data/ds10k/side/2026_05_06_drive_0003_sync data/ds10k/side/2026_05_07_drive_0003_sync data/ds10k/side/2026_05_08_drive_0003_sync data/ds10k/side/2026_05_09_drive_0003_sync data/ds10k/side/2026_05_10_drive_0003_sync --base default --name network --checkpoint checkpoints/cpu-small.pt --error-model ar1_chain --out configs/fusion/network.yaml
# On 2026-12-18T18:09:41Z, satfuse 0.5.0.
# Do not edit by hand: re-run the command (provenance.figures holds the measurements behind each number).
name: network
crossview:
  kernel: cauchy
  kernel_threshold: 3.155
  cov_scale: {longitudinal: 0.9858, lateral: 0.3848, yaw: 0.0006261}
  cov_power: {longitudinal: 0.65, lateral: 0.0, yaw: 0.0}
  claim_correlation: 0.7
  min_score: 0.0
  error_correlation_s: {longitudinal: 1.54, lateral: 2.087, yaw: 1.871}
  error_model: ar1_chain
  bias:
    enabled: false
    sigma_long_m: 1.0
    sigma_lat_m: 0.5
    sigma_yaw_rad: 0.02
    tau_s: 10.0
  frame_match_max_dt_s: 0.02
  min_sigma_m: 0.05
  min_sigma_yaw_rad: 0.002
gps:
  kernel: huber
  kernel_threshold: 3.0
  default_sigma_m: 2.83
  sigma_scale: 1.033
  attach_max_dt_s: 0.15
  max_speed_mps: 60.0
  dropout_gap_s: 3.0
  bias: {enabled: true, tau_s: 60.0, sigma_m: 2.205, variance_fraction: 0.5}
odometry:
  sigma_long_m: [0.002823, 0.09613]
  sigma_lat_m: [0.001, 0.0001662]
  sigma_yaw_rad: [0.001515, 0.0, 0.0]
  T_body_sensor: [0.0, 0.0, 0.0]
  max_sample_gap_s: 0.5
  bridge_sigma_mps: 3.0
  bridge_sigma_yaw_radps: 0.3
  scale_calibration:
    enabled: true
    window_m: 800.0
    min_distance_m: 100.0
    settle_frames: 50
    chord_frames: 5
    min_chord_m: 0.5
    update_every_frames: 10
    max_deviation: 0.05
    sigma_long_m: [0.02, 0.02]
    batch: true
    online: true
  error_model: random_walk
  gauss_markov:
    sigma_m: 0.8
    sigma_yaw_rad: 0.01
    correlation_m: 250.0
    correlation_yaw_m: 10.0
    alignment_segment_m: null
    alignment_link_m: 0.5
    alignment_link_rad: 0.005
solver:
  max_iterations: 100
  relative_error_tol: 1.0e-06
  absolute_error_tol: 1.0e-06
  marginals: inliers
  inlier_chi2: 16.27
isam2:
  relinearize_threshold: 0.05
  relinearize_skip: 1
  partial_relinearization_check: true
  fixed_lag_s: null
  output_lags_s: [2.0, 5.0]
  crossview_latency_frames: 0
  crossview_gate:
    enabled: true
    chi2: 16.27
    startup_chi2: 13.82
    established_sigma_m: 5.0
    startup_gps_wait_s: 2.0
    gps_agreement_max_dt_s: 1.0
    startup_consensus_rows: 3
    heading_sigma_deg: 5.0
    inflate: false
    heading_consensus_rows: 5
    startup_chi2_1dof: 10.83
    reopen_after_rejects: 30
provenance:
  command: satfuse fit-noise --drive data/ds10k/raw_data/2026_05_04/2026_05_04_drive_0003_sync data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync
    data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync
    data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync
    data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync --sidecars data/ds10k/side/2026_05_04_drive_0003_sync
    data/ds10k/side/2026_05_05_drive_0003_sync data/ds10k/side/2026_05_06_drive_0003_sync data/ds10k/side/2026_05_07_drive_0003_sync
    data/ds10k/side/2026_05_08_drive_0003_sync data/ds10k/side/2026_05_09_drive_0003_sync data/ds10k/side/2026_05_10_drive_0003_sync
    --base default --name network --checkpoint checkpoints/cpu-small.pt --error-model ar1_chain --out
    configs/fusion/network.yaml
  date_utc: '2026-12-18T18:09:41Z'
  satfuse_version: 0.5.0
  base: default
  checkpoint: checkpoints/cpu-small.pt
  checkpoint_sha256: fdb31e325169e85da9584ae1cd18e507e29ebd887b19ac74f04e954af2ff03e7
  drives:
  - data/ds10k/raw_data/2026_05_04/2026_05_04_drive_0003_sync
  - data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync
  - data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync
  - data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync
  - data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync
  - data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync
  - data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync
  figures:
    inputs:
    - drive: data/ds10k/raw_data/2026_05_04/2026_05_04_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_04_drive_0003_sync
      crossview: null
      vo: null
      frames: 250
      crossview_rows: 180
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_05_drive_0003_sync
      crossview: null
      vo: null
      frames: 250
      crossview_rows: 180
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_06_drive_0003_sync
      crossview: null
      vo: null
      frames: 250
      crossview_rows: 2
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_07_drive_0003_sync
      crossview: null
      vo: null
      frames: 250
      crossview_rows: 82
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_08_drive_0003_sync
      crossview: null
      vo: null
      frames: 250
      crossview_rows: 17
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_09_drive_0003_sync
      crossview: null
      vo: null
      frames: 250
      crossview_rows: 180
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_10_drive_0003_sync
      crossview: null
      vo: null
      frames: 250
      crossview_rows: 180
      gps_fixes: 25
    crossview:
      drives: 7
      rows: 821
      cov_scale:
        value: {longitudinal: 0.9858, lateral: 0.3848, yaw: 0.0006261}
        rule: 'per axis (vehicle frame of the true pose): s = mean(e^2 / C^p), C the claimed variance
          and p cov_power, over the rows that are not gross failures; those found with the core (s with
          median(e^2 / (s C^p + floor)) = 0.454936, chi-square 1 dof median), iterated until the set settles'
        core: {longitudinal: 0.681, lateral: 0.3404, yaw: 0.0003432}
        all_rows_core: {longitudinal: 0.681, lateral: 0.3404, yaw: 0.0003432}
        iterations: 1
      cov_power:
        value: {longitudinal: 0.65, lateral: 0.0, yaw: 0.0}
        rule: per axis, the power p in 0..1 (step 0.05) of the claimed variance with the highest Gaussian
          likelihood of the rows that are not gross failures, variance s C^p + floor with s from mean(e^2
          / (s C^p + floor)) = 1
        neg_log_likelihood: {longitudinal: 914.367, lateral: 18.432, yaw: -2617.34}
        neg_log_likelihood_at_1: {longitudinal: 984.907, lateral: 695.727, yaw: -1960.74}
        neg_log_likelihood_at_0: {longitudinal: 1141.9, lateral: 18.432, yaw: -2617.34}
      claim_correlation:
        value: 0.7
        rule: the factor on the claim's correlation coefficients between the axes, in 0..1, with the highest
          3-dof Gaussian likelihood of the rows that are not gross failures under the fitted scale and
          power
        neg_log_likelihood: -1925.85
        neg_log_likelihood_at_1: -1240.77
        neg_log_likelihood_at_0: -1675.83
      gross_failures:
        rule: 3-dof squared Mahalanobis distance under the fitted covariance above 10 x 16.27 (ten times
          the core's chi-square 3 dof 99.9 % bound)
        rows: 0
        share: 0.0
        median_m: null
      kernel_threshold:
        value: 3.155
        rule: 95% quantile of the whitened distance sqrt(d2) of the rows that are not gross failures (the
          fitted covariance)
      error_correlation_s:
        value: {longitudinal: 1.54, lateral: 2.087, yaw: 1.871}
        rule: AR(1) time with the integrated autocorrelation time (fusion.metrics.integrated_correlation_s)
          of the signed errors divided by their modelled sigma sqrt(s C^p + floor), rows that are not
          gross failures, on each drive's frame grid
        integrated_s: {longitudinal: 1.54, lateral: 2.087, yaw: 1.871}
        e_folding_s: {longitudinal: 0.7828, lateral: 0.9099, yaw: 1.065}
        frame_period_s: 0.0999999
        rows: 821
        e_folding_lower_bounds: []
      error_mean: {longitudinal: 0.172082, lateral: 0.20185, yaw: -0.00179905}
      position_error_median_m: 1.23807
      per_drive:
      - drive: data/ds10k/raw_data/2026_05_04/2026_05_04_drive_0003_sync
        rows: 180
        failure_share: 0.0
        core_variance_scale: {longitudinal: 1.04332, lateral: 0.618166, yaw: 0.000353688}
      - drive: data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync
        rows: 180
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.655778, lateral: 0.377296, yaw: 0.000385395}
      - drive: data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync
        rows: 2
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.157674, lateral: 0.852635, yaw: 7.43402e-05}
      - drive: data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync
        rows: 82
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.267828, lateral: 0.250337, yaw: 0.000151778}
      - drive: data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync
        rows: 17
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.633329, lateral: 0.11633, yaw: 0.000243565}
      - drive: data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync
        rows: 180
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.659026, lateral: 0.0995676, yaw: 0.000492253}
      - drive: data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync
        rows: 180
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.691658, lateral: 0.653914, yaw: 0.000458021}
    gps:
      drives: 7
      fixes: 175
      outliers:
        rows: 0
        rule: fixes beyond the 99.9 % circle (chi-square 2 dof) of sigma = sqrt(median(|e|^2) / 2 ln 2)
          are left out of the fit
      fix_period_s: 1.0
      longest_drive_s: 24.0
      total_sigma_m:
        value: 2.92267
        rule: s^2 = mean(e^2) over both axes; sigma_scale = s / median(reported sigma_h); default_sigma_m
          = that median
      reported_sigma_median_m: 2.83
      white_sigma_m:
        value: 1.91832
        rule: 's_w^2: the intercept of g(L) = s_w^2 + s_b^2 (1 - exp(-L dt / tau)), weighted (pairs /
          g^2) least squares over the lags L >= 1 with >= 20 pairs of fixes; fusion.graph FactorFactory.split_sigma
          gives it back from the written values'
      bias_sigma_m:
        value: 2.205
        rule: s_b^2 = s^2 - s_w^2, clipped to [0.01, 0.96] of s^2
        clipped: false
        variogram_sill: 2.64053
      tau_s:
        value: 60.0
        source: 'base: the variogram does not level off over the lags measured (longest 24 s)'
        fitted_but_not_used: 250.0
      autocovariance_m2:
      - {lag_s: 0.0, pairs: 175, C: 8.542, variogram: 0.0}
      - {lag_s: 1.0, pairs: 168, C: 4.54935, variogram: 3.97889}
      - {lag_s: 2.0, pairs: 161, C: 4.79134, variogram: 3.73134}
      - {lag_s: 3.0, pairs: 154, C: 4.42644, variogram: 4.08549}
      - {lag_s: 4.0, pairs: 147, C: 4.65354, variogram: 3.87704}
      - {lag_s: 5.0, pairs: 140, C: 4.80607, variogram: 3.67957}
      - {lag_s: 6.0, pairs: 133, C: 4.77704, variogram: 3.72668}
      - {lag_s: 7.0, pairs: 126, C: 4.98354, variogram: 3.37715}
      - {lag_s: 8.0, pairs: 119, C: 4.69834, variogram: 3.6313}
      - {lag_s: 9.0, pairs: 112, C: 4.16188, variogram: 4.15451}
      - {lag_s: 10.0, pairs: 105, C: 4.62079, variogram: 3.77466}
      - {lag_s: 11.0, pairs: 98, C: 4.2677, variogram: 4.31476}
      - {lag_s: 12.0, pairs: 91, C: 4.52019, variogram: 4.09961}
      - {lag_s: 13.0, pairs: 84, C: 4.34505, variogram: 4.11266}
      - {lag_s: 14.0, pairs: 77, C: 4.75703, variogram: 3.73347}
      - {lag_s: 15.0, pairs: 70, C: 4.82428, variogram: 3.93754}
      - {lag_s: 16.0, pairs: 63, C: 3.97161, variogram: 4.97145}
      - {lag_s: 17.0, pairs: 56, C: 4.00601, variogram: 4.98724}
      - {lag_s: 18.0, pairs: 49, C: 3.7793, variogram: 5.22892}
      - {lag_s: 19.0, pairs: 42, C: 4.84318, variogram: 3.82003}
      - {lag_s: 20.0, pairs: 35, C: 4.89435, variogram: 3.87304}
      - {lag_s: 21.0, pairs: 28, C: 4.76161, variogram: 3.84032}
      - {lag_s: 22.0, pairs: 21, C: 3.30956, variogram: 5.45288}
      - {lag_s: 23.0, pairs: 14, C: 4.2846, variogram: 4.47947}
      - {lag_s: 24.0, pairs: 7, C: 4.59698, variogram: 4.27525}
    odometry:
      rule: 'per axis, sigma_i = a + b d_i (+ c |turn_i| for yaw), a, b, c >= 0, d and turn from the odometry''s
        own motion: least squares on variance, each overlapping window of [1, 5, 10, 20, 50] frames within
        a drive (none over a bridged interval) one equation, its squared summed body-frame error against
        the random-walk variance sum_i sigma_i^2; unweighted, so the longest windows count most: where
        the error persists (scale, gyro bias) the model is right at the longest horizon and wider than
        observed below it'
      intervals: 1743
      windows:
      - frames: 1
        windows: 1743
        observed_sigma: {longitudinal: 0.012087, lateral: 0.000248155, yaw: 0.000453795}
        model_sigma: {longitudinal: 0.0746627, lateral: 0.00110922, yaw: 0.001515}
      - frames: 5
        windows: 1715
        observed_sigma: {longitudinal: 0.0587928, lateral: 0.000764082, yaw: 0.00160634}
        model_sigma: {longitudinal: 0.167394, lateral: 0.0024817, yaw: 0.00338764}
      - frames: 10
        windows: 1680
        observed_sigma: {longitudinal: 0.116785, lateral: 0.00125092, yaw: 0.00269348}
        model_sigma: {longitudinal: 0.237548, lateral: 0.00351227, yaw: 0.00479085}
      - frames: 20
        windows: 1610
        observed_sigma: {longitudinal: 0.232702, lateral: 0.00209598, yaw: 0.0048762}
        model_sigma: {longitudinal: 0.338337, lateral: 0.00497472, yaw: 0.00677529}
      - frames: 50
        windows: 1400
        observed_sigma: {longitudinal: 0.578561, lateral: 0.00432997, yaw: 0.0113955}
        model_sigma: {longitudinal: 0.547208, lateral: 0.00789836, yaw: 0.0107127}
      yaw_turn_term:
        source: fitted
        turn_rms_rad: 0.0128577
        unexplained_by_distance: 0.99463
      floored:
        axes:
        - lateral
        rule: 'a at least [0.001, 0.001, 0.0001] (m, m, rad): a zero sigma would make a factor''s information
          infinite'
      scale_calibration: 'scale calibration is enabled in the base: the calibrated along-track sigma scale_calibration.sigma_long_m
        [0.02, 0.02] is kept from it (it belongs to motions after calibration)'
