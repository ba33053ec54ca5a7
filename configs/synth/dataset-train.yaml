# Extra training pairs only (`satfuse simulate --dataset --config dataset-train`): 24 towns,
# 4 drives of 125 frames each, every drive in train (no val/test: those come from the
# default data set, whose unseen towns stay unseen). Shorter drives, more towns: neighbouring
# frames are nearly the same pair, so diversity comes from towns and routes. 12,000 pairs.
towns: 24
unseen_towns: 0
styles: [urban, suburban]
town_size_m: [500.0, 500.0]
drives_per_town: 4
frames_per_drive: 125
val_drives_per_town: 0
test1_drives_per_town: 0
noise_lon_m: 20.0
noise_lat_m: 20.0
noise_yaw_deg: 10.0
workers: 2
camera:
  model: pinhole
  width_px: 512
  height_px: 160
  camera_height_m: 1.65
satellite:
  m_per_px: 0.2
png_compression: 1
