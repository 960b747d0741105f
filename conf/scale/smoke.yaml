# @package _global_
# Tests: every stage in seconds. A scale only sets numbers; it never changes code paths.
scale_name: smoke
simulator:
  resolution: 32
dataset:
  num_episodes:
    train: 8
    val_seen: 4
    val_unseen: 4
trainer:
  max_epochs: 1
