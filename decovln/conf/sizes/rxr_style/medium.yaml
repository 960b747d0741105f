# Twice small's train episodes; val splits as small.
num_episodes:
  train: 800
  val_seen: 50
  val_unseen: 100
