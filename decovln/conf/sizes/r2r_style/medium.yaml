# Twice small's train episodes (20 a house); val splits as small, so val_unseen holds the same episodes.
defaults:
  - small
  - _self_
num_episodes:
  train: 2000
