num_episodes:             # R2R-CE's split sizes
  train: 10819
  val_seen: 778
  val_unseen: 1839
