# @package _global_
# Paper scale (GPU): image size, model size and data sizes as in the paper.
scale_name: paper
simulator:
  resolution: 224
dataset:
  num_episodes:
    train: 10819
    val_seen: 778
    val_unseen: 1839
