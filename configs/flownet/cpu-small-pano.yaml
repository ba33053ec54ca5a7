# The shipped panorama network (checkpoints/cpu-small-pano.pt): cpu-small for north-aligned
# equirectangular panoramas (the synthetic towns' panorama mode, VIGOR-like), fine-tuned in one
# cosine cycle (2e-4 -> 1e-5, 5 epochs of 160 steps) from the shipped pinhole weights
# (checkpoints/cpu-small.pt: only the BEV projection differs, and it has no weights) on the
# synthetic panorama set data/pano (checkpoints/README.md gives the commands). Sizes as
# experiments/cpu-small-pano-stage1.yaml explains them: 384 x 192 ground, cpu-small's
# satellite side, channels and 3 GRU iterations. Every training panorama is rolled by +-30 deg
# (experiments/cpu-small-pano-stage2.yaml's finding): the 16-hypothesis heading search (22.5
# deg apart) then hands the network a heading it has seen at the nearest hypothesis and at its
# two neighbours. These weights have seen synthetic towns only.
name: cpu-small-pano`, the name it was trained
# under: the preset hash that `--resume` checks includes the name.
name: cpu-small-pano
model:
  camera_model: panorama
  ground_width_px: 384
  ground_height_px: 192
  sat_size_px: 192
  m_per_px: 0.5
  feature_centre_px: 0.0  # torchvision's ResNet18 centres cell i on pixel 8 i (config.py)
  feature_dim: 48
  hidden_dim: 48
  context_dim: 32
  motion_dim: 48
  corr_levels: 4
  corr_radius: 4
  iters: 3  # the iterations it trains with: beyond them the GRU drifts (docs/flownet.md)
  refine_res_blocks: 1
  upsample_every_iter: false
  pose_from_full_res: false
  init_flow_from_correlation: true
train:
  batch_size: 8
  lr: 2.0e-4
  lr_final: 1.0e-5
  beta1: 0.9
  beta2: 0.999
  weight_decay: 1.0e-4
  epochs: 5
  epoch_size: 1280
  train_iters: 3
  gamma: 0.8
  switch_epoch: 0
  kappa_initial: 200.0
  kappa_final: 20.0
  alpha: 100.0
  beta_initial: 1.0
  beta_final: 10.0
  yaw_loss_per_deg: 1.0
  corr_ce_weight: 10.0
  grad_clip: 1.0
  augment_mirror_prob: 0.5
  augment_photometric: 0.2
  rotation_range_deg: 30.0
  noise_curriculum: [[0, 1.0]]
  seed: 9
  num_workers: 0
  checkpoint_every_steps: 50
  val_every_epochs: 1
  val_samples: 96
