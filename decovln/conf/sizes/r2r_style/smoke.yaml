num_episodes:
  train: 8
  val_seen: 4
  val_unseen: 4
