# Procedural PyBullet houses (the embedded benchmark). Geometry and actions as VLN-CE.
defaults:
  - _self_
  - /sizes/houses@_here_: ${scale}   # per-scale numbers: conf/sizes/houses/<scale>.yaml

name: houses
seed: ${seed}
num_train_scenes: 20
num_val_unseen_scenes: 6
min_rooms: 3
max_rooms: 8
resolution: 64
hfov: 90.0
camera_height: 1.25
forward_step: 0.25
turn_angle: 15.0
max_steps: 500
success_distance: 3.0
agent_radius: 0.18
grid_resolution: 0.05
forward_noise: 0.0
turn_noise: 0.0
# Depth is clipped here (metres); far plane of the camera.
max_depth: 10.0
# Scenes whose navigation grids (and cached geodesic fields) stay in memory per env.
scene_cache_size: 8
# Geodesic fields (one per goal or reference path, ~0.3 MB at scale=small) kept per scene's grid; changes no
# result, only what is recomputed (the policy server keeps 2 per session: serve.max_sessions x 2).
field_cache_size: 128
# false: black frames without rendering (geometry-only rollouts such as expert ground truth)
render_observations: true
