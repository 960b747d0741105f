num_episodes:
  train: 1000
  val_seen: 50
  val_unseen: 100
