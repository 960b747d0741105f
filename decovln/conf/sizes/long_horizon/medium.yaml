# Twice small's train episodes; the evaluated splits as small.
defaults:
  - small
  - _self_
num_episodes:
  train: 800
