# Twice small's train episodes; val splits as small.
defaults:
  - small
  - _self_
num_episodes:
  train: 800
