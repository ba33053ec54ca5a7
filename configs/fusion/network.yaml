# Fusion preset 'network': its sensor noise models fitted by `satfuse fit-noise` on 7 drive(s) with ground truth; every other setting from the preset 'default'.
# Made by: satfuse fit-noise --drive data/ds10k/raw_data/2026_05_04/2026_05_04_drive_0003_sync data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync --sidecars data/ds10k/side/2026_05_04_drive_0003_sync data/ds10k/side/2026_05_05_drive_0003_sync data/ds10k/side/2026_05_06_drive_0003_sync data/ds10k/side/2026_05_07_drive_0003_sync data/ds10k/side/2026_05_08_drive_0003_sync data/ds10k/side/2026_05_09_drive_0003_sync data/ds10k/side/2026_05_10_drive_0003_sync --crossview data/ds10k/side/2026_05_04_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_05_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_06_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_07_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_08_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_09_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_10_drive_0003_sync/crossview_offline.csv --base default --name network --checkpoint checkpoints/cpu-small.pt --error-model ar1_chain --out configs/fusion/network.yaml
# On 2026-12-24T03:58:46Z, satfuse 0.7.1.
# Do not edit by hand: re-run the command (provenance.figures holds the measurements behind each number).
name: network
crossview:
  kernel: cauchy
  kernel_threshold: 3.191
  cov_scale: {longitudinal: 1.861, lateral: 0.2497, yaw: 0.0004685}
  cov_power: {longitudinal: 0.45, lateral: 0.0, yaw: 0.0}
  claim_correlation: 0.75
  score_power: {longitudinal: 1.5, lateral: 0.7, yaw: 0.7}
  score_ref: 0.01244
  min_score: 0.0
  error_correlation_s: {longitudinal: 1.219, lateral: 2.516, yaw: 1.516}
  error_model: ar1_chain
  bias:
    enabled: false
    sigma_long_m: 1.0
    sigma_lat_m: 0.5
    sigma_yaw_rad: 0.02
    tau_s: 10.0
  adapt:
    enabled: true
    reference: {longitudinal: 0.6312, lateral: 0.8035, yaw: 0.5214}
    min_rows: 50
  frame_match_max_dt_s: 0.02
  min_sigma_m: 0.05
  min_sigma_yaw_rad: 0.002
gps:
  kernel: huber
  kernel_threshold: 3.0
  default_sigma_m: 2.83
  sigma_scale: 0.9485
  attach_max_dt_s: 0.15
  max_speed_mps: 60.0
  dropout_gap_s: 3.0
  bias: {enabled: true, tau_s: 60.0, sigma_m: 1.912, variance_fraction: 0.5}
odometry:
  sigma_long_m: [0.01121, 0.08574]
  sigma_lat_m: [0.001, 0.0009212]
  sigma_yaw_rad: [0.0009482, 0.0007622, 0.0]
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
    sigma_long_m: [0.02399, 0.02745]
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
  factorization: auto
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
    --crossview data/ds10k/side/2026_05_04_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_05_drive_0003_sync/crossview_offline.csv
    data/ds10k/side/2026_05_06_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_07_drive_0003_sync/crossview_offline.csv
    data/ds10k/side/2026_05_08_drive_0003_sync/crossview_offline.csv data/ds10k/side/2026_05_09_drive_0003_sync/crossview_offline.csv
    data/ds10k/side/2026_05_10_drive_0003_sync/crossview_offline.csv --base default --name network --checkpoint
    checkpoints/cpu-small.pt --error-model ar1_chain --out configs/fusion/network.yaml
  date_utc: '2026-12-24T03:58:46Z'
  satfuse_version: 0.7.1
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
      crossview: data/ds10k/side/2026_05_04_drive_0003_sync/crossview_offline.csv
      vo: null
      frames: 250
      crossview_rows: 250
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_05_drive_0003_sync
      crossview: data/ds10k/side/2026_05_05_drive_0003_sync/crossview_offline.csv
      vo: null
      frames: 250
      crossview_rows: 250
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_06_drive_0003_sync
      crossview: data/ds10k/side/2026_05_06_drive_0003_sync/crossview_offline.csv
      vo: null
      frames: 250
      crossview_rows: 71
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_07_drive_0003_sync
      crossview: data/ds10k/side/2026_05_07_drive_0003_sync/crossview_offline.csv
      vo: null
      frames: 250
      crossview_rows: 103
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_08_drive_0003_sync
      crossview: data/ds10k/side/2026_05_08_drive_0003_sync/crossview_offline.csv
      vo: null
      frames: 250
      crossview_rows: 111
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_09_drive_0003_sync
      crossview: data/ds10k/side/2026_05_09_drive_0003_sync/crossview_offline.csv
      vo: null
      frames: 250
      crossview_rows: 250
      gps_fixes: 25
    - drive: data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync
      sidecars: data/ds10k/side/2026_05_10_drive_0003_sync
      crossview: data/ds10k/side/2026_05_10_drive_0003_sync/crossview_offline.csv
      vo: null
      frames: 250
      crossview_rows: 250
      gps_fixes: 25
    crossview:
      drives: 7
      rows: 1285
      cov_scale:
        value: {longitudinal: 1.861, lateral: 0.2497, yaw: 0.0004685}
        rule: 'per axis (vehicle frame of the true pose): s = mean(e^2 / C^p), C the claimed variance
          and p cov_power, over the rows that are not gross failures; those found with the core (s with
          median(e^2 / (s C^p + floor)) = 0.454936, chi-square 1 dof median), iterated until the set settles'
        core: {longitudinal: 0.9992, lateral: 0.2138, yaw: 0.0002119}
        all_rows_core: {longitudinal: 0.9992, lateral: 0.2138, yaw: 0.0002119}
        iterations: 1
      cov_power:
        value: {longitudinal: 0.45, lateral: 0.0, yaw: 0.0}
        rule: per axis, the power p in 0..1 (step 0.05) of the claimed variance with the highest Gaussian
          likelihood of the rows that are not gross failures, variance s C^p r^-q + floor (r the row's
          score over score_ref, q score_power, fitted with p) with s from mean(e^2 / (s C^p r^-q + floor))
          = 1
        neg_log_likelihood: {longitudinal: 1695.34, lateral: -209.455, yaw: -4243.34}
        neg_log_likelihood_at_1: {longitudinal: 1959.77, lateral: 700.883, yaw: -3359.57}
        neg_log_likelihood_at_0: {longitudinal: 1912.18, lateral: -209.455, yaw: -4243.34}
      score_power:
        value: {longitudinal: 1.5, lateral: 0.7, yaw: 0.7}
        score_ref: 0.01244
        rule: per axis, the power q in 0..3 (step 0.1) of the inverse relative score r = score / score_ref,
          fitted with cov_power by the same likelihood; score_ref the rows' median score
        neg_log_likelihood_without_score: {longitudinal: 1783.82, lateral: -177.167, yaw: -4219.84}
        score_quantiles:
          '5': 0.0047044
          '25': 0.009279
          '50': 0.012441
          '75': 0.015513
          '95': 0.019011
      claim_correlation:
        value: 0.75
        rule: the factor on the claim's correlation coefficients between the axes, in 0..1, with the highest
          3-dof Gaussian likelihood of the rows that are not gross failures under the fitted scale and
          power
        neg_log_likelihood: -3126.28
        neg_log_likelihood_at_1: -2211.38
        neg_log_likelihood_at_0: -2742.58
      gross_failures:
        rule: 3-dof squared Mahalanobis distance under the fitted covariance above 10 x 16.27 (ten times
          the core's chi-square 3 dof 99.9 % bound)
        rows: 0
        share: 0.0
        median_m: null
      kernel_threshold:
        value: 3.191
        rule: 95% quantile of the whitened distance sqrt(d2) of the rows that are not gross failures (the
          fitted covariance)
      error_correlation_s:
        value: {longitudinal: 1.219, lateral: 2.516, yaw: 1.516}
        rule: AR(1) time with the integrated autocorrelation time (fusion.metrics.integrated_correlation_s)
          of the signed errors divided by their modelled sigma sqrt(s C^p + floor), rows that are not
          gross failures, on each drive's frame grid
        integrated_s: {longitudinal: 1.219, lateral: 2.516, yaw: 1.516}
        e_folding_s: {longitudinal: 1.17, lateral: 1.363, yaw: 1.316}
        frame_period_s: 0.0999999
        rows: 1285
        e_folding_lower_bounds: []
      error_mean: {longitudinal: -0.229962, lateral: 0.14881, yaw: -0.00377911}
      position_error_median_m: 1.29104
      per_drive:
      - drive: data/ds10k/raw_data/2026_05_04/2026_05_04_drive_0003_sync
        rows: 250
        failure_share: 0.0
        core_variance_scale: {longitudinal: 1.71705, lateral: 0.270857, yaw: 0.000199183}
      - drive: data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync
        rows: 250
        failure_share: 0.0
        core_variance_scale: {longitudinal: 1.05151, lateral: 0.278155, yaw: 0.000646605}
      - drive: data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync
        rows: 71
        failure_share: 0.0
        core_variance_scale: {longitudinal: 1.42007, lateral: 0.322493, yaw: 4.93598e-05}
      - drive: data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync
        rows: 103
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.781879, lateral: 0.334422, yaw: 0.00016588}
      - drive: data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync
        rows: 111
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.655918, lateral: 0.0509835, yaw: 0.000140267}
      - drive: data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync
        rows: 250
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.868923, lateral: 0.109701, yaw: 0.000199544}
      - drive: data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync
        rows: 250
        failure_share: 0.0
        core_variance_scale: {longitudinal: 0.781991, lateral: 0.305562, yaw: 0.000320186}
      adapt:
        rule: 'per axis, the median over the fit drives (those with at least min_rows accepted rows) of
          each drive''s residual variance factor: median(r^2 / max(R - P, 0.05 R)) / 0.454936 over the
          rows the batch accepts, r the row''s residual about the batch answer, R its covariance, P the
          pose''s marginal, under the preset as fitted'
        value: {longitudinal: 0.6312, lateral: 0.8035, yaw: 0.5214}
        per_drive:
        - drive: data/ds10k/raw_data/2026_05_04/2026_05_04_drive_0003_sync
          rows: 249
          residual_factors: {longitudinal: 1.131, lateral: 2.126, yaw: 0.8453}
          truth_factors: {longitudinal: 0.9246, lateral: 1.098, yaw: 0.4298}
        - drive: data/ds10k/raw_data/2026_05_05/2026_05_05_drive_0003_sync
          rows: 241
          residual_factors: {longitudinal: 0.6312, lateral: 0.4979, yaw: 0.5214}
          truth_factors: {longitudinal: 0.5622, lateral: 1.081, yaw: 1.376}
        - drive: data/ds10k/raw_data/2026_05_06/2026_05_06_drive_0003_sync
          rows: 71
          residual_factors: {longitudinal: 0.701, lateral: 0.3606, yaw: 0.08776}
          truth_factors: {longitudinal: 0.761, lateral: 1.289, yaw: 0.1126}
        - drive: data/ds10k/raw_data/2026_05_07/2026_05_07_drive_0003_sync
          rows: 103
          residual_factors: {longitudinal: 0.2212, lateral: 1.08, yaw: 0.5093}
          truth_factors: {longitudinal: 0.4224, lateral: 1.382, yaw: 0.3603}
        - drive: data/ds10k/raw_data/2026_05_08/2026_05_08_drive_0003_sync
          rows: 111
          residual_factors: {longitudinal: 1.05, lateral: 0.2916, yaw: 0.4145}
          truth_factors: {longitudinal: 0.3522, lateral: 0.211, yaw: 0.3032}
        - drive: data/ds10k/raw_data/2026_05_09/2026_05_09_drive_0003_sync
          rows: 243
          residual_factors: {longitudinal: 0.6188, lateral: 0.8035, yaw: 1.216}
          truth_factors: {longitudinal: 0.4667, lateral: 0.4483, yaw: 0.4314}
        - drive: data/ds10k/raw_data/2026_05_10/2026_05_10_drive_0003_sync
          rows: 250
          residual_factors: {longitudinal: 0.4665, lateral: 0.8995, yaw: 0.6608}
          truth_factors: {longitudinal: 0.4206, lateral: 1.208, yaw: 0.6863}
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
        value: 2.68416
        rule: s^2 = mean(e^2) over both axes; sigma_scale = s / median(reported sigma_h); default_sigma_m
          = that median
      reported_sigma_median_m: 2.83
      white_sigma_m:
        value: 1.88388
        rule: 's_w^2: the intercept of g(L) = s_w^2 + s_b^2 (1 - exp(-L dt / tau)), weighted (pairs /
          g^2) least squares over the lags L >= 1 with >= 20 pairs of fixes; fusion.graph FactorFactory.split_sigma
          gives it back from the written values'
      bias_sigma_m:
        value: 1.912
        rule: s_b^2 = s^2 - s_w^2, clipped to [0.01, 0.96] of s^2
        clipped: false
        variogram_sill: 4.1224
      tau_s:
        value: 60.0
        source: 'base: the variogram does not level off over the lags measured (longest 24 s)'
        fitted_but_not_used: 250.0
      autocovariance_m2:
      - {lag_s: 0.0, pairs: 175, C: 7.20473, variogram: 0.0}
      - {lag_s: 1.0, pairs: 168, C: 3.17884, variogram: 3.92437}
      - {lag_s: 2.0, pairs: 161, C: 3.16856, variogram: 3.90439}
      - {lag_s: 3.0, pairs: 154, C: 2.90827, variogram: 4.1109}
      - {lag_s: 4.0, pairs: 147, C: 3.09001, variogram: 3.92734}
      - {lag_s: 5.0, pairs: 140, C: 3.23359, variogram: 3.69054}
      - {lag_s: 6.0, pairs: 133, C: 3.1929, variogram: 3.75466}
      - {lag_s: 7.0, pairs: 126, C: 3.45197, variogram: 3.36198}
      - {lag_s: 8.0, pairs: 119, C: 3.04791, variogram: 3.76006}
      - {lag_s: 9.0, pairs: 112, C: 2.44573, variogram: 4.36722}
      - {lag_s: 10.0, pairs: 105, C: 2.93427, variogram: 4.09132}
      - {lag_s: 11.0, pairs: 98, C: 2.48954, variogram: 4.69276}
      - {lag_s: 12.0, pairs: 91, C: 2.83795, variogram: 4.35285}
      - {lag_s: 13.0, pairs: 84, C: 2.8407, variogram: 4.37913}
      - {lag_s: 14.0, pairs: 77, C: 3.07689, variogram: 4.15638}
      - {lag_s: 15.0, pairs: 70, C: 3.13636, variogram: 4.33708}
      - {lag_s: 16.0, pairs: 63, C: 2.48815, variogram: 5.41307}
      - {lag_s: 17.0, pairs: 56, C: 2.24311, variogram: 5.80474}
      - {lag_s: 18.0, pairs: 49, C: 2.39856, variogram: 5.81103}
      - {lag_s: 19.0, pairs: 42, C: 3.59938, variogram: 4.41972}
      - {lag_s: 20.0, pairs: 35, C: 3.36624, variogram: 4.96088}
      - {lag_s: 21.0, pairs: 28, C: 3.21381, variogram: 4.97467}
      - {lag_s: 22.0, pairs: 21, C: 2.14284, variogram: 6.42263}
      - {lag_s: 23.0, pairs: 14, C: 1.71132, variogram: 7.00894}
      - {lag_s: 24.0, pairs: 7, C: 1.74476, variogram: 7.89651}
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
        observed_sigma: {longitudinal: 0.0116955, lateral: 0.000253869, yaw: 0.00044595}
        model_sigma: {longitudinal: 0.0744126, lateral: 0.00163534, yaw: 0.00147126}
      - frames: 5
        windows: 1715
        observed_sigma: {longitudinal: 0.0569161, lateral: 0.000823264, yaw: 0.00159475}
        model_sigma: {longitudinal: 0.166828, lateral: 0.00366338, yaw: 0.00329544}
      - frames: 10
        windows: 1680
        observed_sigma: {longitudinal: 0.11331, lateral: 0.001406, yaw: 0.00267062}
        model_sigma: {longitudinal: 0.236733, lateral: 0.00519309, yaw: 0.00467083}
      - frames: 20
        windows: 1610
        observed_sigma: {longitudinal: 0.22693, lateral: 0.00243139, yaw: 0.00483297}
        model_sigma: {longitudinal: 0.337142, lateral: 0.00738001, yaw: 0.00663582}
      - frames: 50
        windows: 1400
        observed_sigma: {longitudinal: 0.57422, lateral: 0.00525372, yaw: 0.0113258}
        model_sigma: {longitudinal: 0.544627, lateral: 0.0118282, yaw: 0.010626}
      yaw_turn_term:
        source: fitted
        turn_rms_rad: 0.0128836
        unexplained_by_distance: 0.995056
      floored:
        axes:
        - lateral
        rule: 'a at least [0.001, 0.001, 0.0001] (m, m, rad): a zero sigma would make a factor''s information
          infinite'
      scale_calibration:
        rule: 'the batch''s calibration on each drive (its first pass: the fitted preset, Huber, no calibration;
          fusion.calibration.batch_scale), then sigma = a + b d on the calibrated motions'' along-track
          error, as for the raw motions'
        median_scale_per_drive: [1.007, 0.9964, 0.9971, 1.008, 0.9937, 0.9838, 0.9924]
        windows:
        - {frames: 1, observed_sigma_m: 0.00727467, model_sigma_m: 0.0430014}
        - {frames: 5, observed_sigma_m: 0.0335728, model_sigma_m: 0.0963457}
        - {frames: 10, observed_sigma_m: 0.0658092, model_sigma_m: 0.136608}
        - {frames: 20, observed_sigma_m: 0.130644, model_sigma_m: 0.194225}
        - {frames: 50, observed_sigma_m: 0.329729, model_sigma_m: 0.311721}
