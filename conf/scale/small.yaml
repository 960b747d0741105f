# @package _global_
# The default main job: minutes on a 2-core CPU.
scale_name: small
simulator:
  resolution: 64
dataset:
  num_episodes:
    train: 400
    val_seen: 50
    val_unseen: 100
encoder:
  pretrain:
    frames_per_scene: 100
    val_frames_per_scene: 40
    epochs: 10
