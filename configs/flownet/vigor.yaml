# The paper's VIGOR configuration (Song et al., NeurIPS 2023; their BEV_VIGOR_train.py,
# models_vigor.py and dataLoader/Vigor_dataset.py):
# - ground: the panorama resized to 640 x 320 (W x H: 360 x 180 deg, 0.5625 deg per pixel),
#   equirectangular and north-aligned (camera_model: panorama); camera 2 m above the ground
#   (their grd_height = -2; served by sequences.crossview_dataset.VigorDataset);
# - satellite: 512 px, the 640 px tile's 64x64 feature grid as in KITTI. The paper keeps each
#   city's own resolution (0.1008-0.1181 m/px at 640, i.e. 0.126-0.148 at 512) and passes it
#   per item; satfuse's geometry has one m_per_px, so tiles are resampled to 0.126 m/px:
#   512 px = 64.5 m, Seattle's whole tile (the smallest), and VIGOR positives lie in the
#   tile's central quarter (+-16 to +-19 m), well inside;
# - 256 channels, 12 GRU iterations, Adam 2e-5 (as for KITTI); 40 epochs and batch 5 are
#   their script's defaults; kappa/beta switch at epoch 15 as in the KITTI schedule;
# - the network's blocks are kitti.yaml's: their models_vigor.py builds the same ResNet18
#   encoders and the same RAFT refine, context and update blocks as models_kitti.py.
# Unknown orientation (rotation range 180 deg): `satfuse eval --orientation unknown`
# (a search over --heading-hypotheses rolls of the panorama).
name: vigor
model:
  camera_model: panorama
  ground_width_px: 640
  ground_height_px: 320
  sat_size_px: 512
  m_per_px: 0.126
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
  batch_size: 5
  lr: 2.0e-5
  beta1: 0.9
  beta2: 0.999
  weight_decay: 0.0
  epochs: 40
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
