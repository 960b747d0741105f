num_episodes:
  train: 8
  val_seen: 4
  val_unseen: 4
# the two smoke val_unseen houses have no start-goal pair 10 m apart: shorter paths, still the
# longest of the smoke datasets (r2r_style: 7-15 m at every scale)
min_length: 8.0
max_length: 16.0
