# Twice small's train episodes (20 a house); val splits as small, so val_unseen holds the same episodes.
num_episodes:
  train: 2000
  val_seen: 50
  val_unseen: 100
