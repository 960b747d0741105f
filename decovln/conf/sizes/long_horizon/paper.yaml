num_episodes:
  train: 10819
  val_seen: 778
  val_unseen: 1839
  long_horizon: 1000
