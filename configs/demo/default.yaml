# The embedded default run by `satfuse demo` (and `make demo`): one synthetic urban town of
# 700 m x 700 m, a 60 s drive at 10 Hz seen by a 512x160 front camera, consumer GPS and wheel
# odometry, the shipped cpu-small network as the cross-view front end.
# The town is the first from `seed` whose drive keeps the network's satellite patch (its
# half-diagonal, 67.5 m for cpu-small) plus prior_slack_m inside the mosaic: no frame is
# declined for a patch off the map.
seed: 0
frames: 600
town: urban
town_size_m: 700.0
prior_slack_m: 15.0
town_seed_tries: 50
camera_width_px: 512
camera_height_px: 160
gps: consumer
odometry: wheel
fusion: network
checkpoint: checkpoints/cpu-small.pt
batch_size: 8
threads: 2
tracking_loop: true
