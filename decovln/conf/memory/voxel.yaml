# StreamVLN slow memory with voxel pruning (RGB-D): uniform K frames, newest token per voxel.
defaults:
  - _self_
  - /sizes/voxel@_here_: ${scale}   # per-scale numbers: conf/sizes/voxel/<scale>.yaml

name: voxel
k: 8
voxel_size: 0.5
patch_grid: 8                            # patch tokens per side; set per scale to match the policy
hfov: ${simulator.hfov}
camera_height: ${simulator.camera_height}
max_depth: 10.0
recent_window: 4
