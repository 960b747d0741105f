# Twice small's train episodes; the evaluated splits as small.
num_episodes:
  train: 800
  val_seen: 50
  val_unseen: 100
  long_horizon: 100
