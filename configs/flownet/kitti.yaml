# The paper's configuration (Song et al., NeurIPS 2023, KITTI): ground 1024x256, satellite
# 512x512 at 0.1958 m/px (64x64 feature grid), 256 channels, 12 GRU iterations, Adam 2e-5,
# 25 epochs, kappa 200 -> 20 and beta 1 -> 10 at epoch 15, alpha 100. The network is the
# authors' code block for block (their models_kitti.py, op_flow/, gen_BEV/): ResNet18 to
# layer2 plus two BasicBlocks 128 -> 256; refine and context blocks of a 7x7 conv, six
# residual blocks with InstanceNorm and a 1x1 conv; RAFT's update block (separable GRU,
# motion encoder 324 -> 256 -> 192 and 2 -> 128 -> 64, flow head 256, confidence head
# 128 -> 256 -> 64 -> 1). kitti-paper-text.yaml follows the paper's text instead.
name: kitti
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
  refine_block: raft
  refine_res_blocks: 6
  encoder_tail_blocks: 2
  gru: sep1x5
  motion_corr_dims: [256, 192]
  motion_flow_dims: [128, 64]
  flow_head_dim: 256
  conf_head_dims: [256, 64]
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
