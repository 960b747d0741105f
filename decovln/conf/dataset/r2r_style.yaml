# Short R2R-style episodes generated on the simulator's scenes: geodesic paths of 7-15 m,
# instructions of 2-4 sentences / 25-40 words. The keys of num_episodes are the splits (scale sets them).
defaults:
  - _self_
  - /sizes/r2r_style@_here_: ${scale}   # per-scale numbers: conf/sizes/r2r_style/<scale>.yaml

name: r2r_style
seed: ${seed}
# an episode that cannot be scored (goal outside the house or unreachable, start off the navigable
# area, empty instruction): error (name it and stop) or skip (drop it, warn with the count)
invalid: error
num_episodes:
  train: 400
  val_seen: 50
  val_unseen: 100
min_length: 7.0
max_length: 15.0
# add every train path walked backwards, with its instruction rewritten (reverse augmentation)
reverse: false
success_distance: 3.0
waypoint_spacing: 2.0
goals_per_start: 20
max_starts_per_episode: 50
