# The paper's KITTI sizes and schedule (as kitti.yaml) with the RefineBlock as the paper's
# text describes it (Song et al., NeurIPS 2023: 7x7 conv, one 3x3 residual block, 1x1 conv)
# and the light blocks elsewhere (one BasicBlock after layer2, one 3x3 ConvGRU, narrower
# motion encoder and heads; the text names RAFT's decoder without its widths). The authors'
# code, which produced the published tables, is kitti.yaml; docs/flownet.md compares them.
name: kitti-paper-text
model:
  ground_width_px: 1024
  ground_height_px: 256
  sat_size_px: 512
  m_per_px: 0.1958
  feature_centre_px: 0.0  # torchvision's ResNet18 centres cell i on pixel 8 i (config.py)
  feature_dim: 256
  hidden_dim: 128
  context_dim: 128
  motion_dim: 128
  corr_levels: 4
  corr_radius: 4
  iters: 12
  refine_res_blocks: 1
  upsample_every_iter: true
  pose_from_full_res: true
train:
  batch_size: 8
  lr: 2.0e-5
  beta1: 0.9
  beta2: 0.999
  weight_decay: 0.0
  epochs: 25
  train_iters: 12
  gamma: 0.8
  switch_epoch: 15
  kappa_initial: 200.0
  kappa_final: 20.0
  alpha: 100.0
  beta_initial: 1.0
  beta_final: 10.0
  yaw_loss_per_deg: 1.0
  grad_clip: 1.0
  noise_curriculum: [[0, 1.0]]
  seed: 0
  num_workers: 4
  checkpoint_every_steps: 1000
  val_every_epochs: 1
  val_samples: 512
