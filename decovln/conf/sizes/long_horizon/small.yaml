num_episodes:
  train: 400
  val_seen: 50
  val_unseen: 100
  long_horizon: 100
