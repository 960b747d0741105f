# The paper's long-horizon split: base-style episodes over 18 m plus stitched pairs (end and start
# within join_radius) with a fused instruction, on the scenes of source_split. train / val_* come
# from the base dataset, so this dataset yields four splits.
defaults:
  - _self_
  - /sizes/long_horizon@_here_: ${scale}   # per-scale numbers: conf/sizes/long_horizon/<scale>.yaml

name: long_horizon
seed: ${seed}
base:
  name: r2r_style
  seed: ${seed}
# an episode that cannot be scored (goal outside the house or unreachable, start off the navigable
# area, empty instruction): error (name it and stop) or skip (drop it, warn with the count)
invalid: error
num_episodes:
  train: 400
  val_seen: 50
  val_unseen: 100
  long_horizon: 100
source_split: val_unseen
min_length: 18.0
join_radius: 1.5
pool_size: 500
pool_min_length: 5.0
pool_max_length: 25.0
# a stitched pair is kept only if its goal is farther than this (geodesic, m) from every point of the
# first path: the success distance, so that stopping early never succeeds
goal_clearance: 3.0
