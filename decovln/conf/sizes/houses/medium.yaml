# Twice small's train houses; the same held-out houses (a scene's layout depends on its id and seed only).
defaults:
  - small
  - _self_
num_train_scenes: 100
