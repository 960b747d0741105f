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
encoder:
  patch_size: 16
  hidden_size: 384
  num_layers: 6
  num_heads: 6
  embed_dim: 256
  vocab_size: 4000
  device: cuda
  pretrain:
    frames_per_scene: 1000
    val_frames_per_scene: 100
    epochs: 20
    batch_size: 256
    lr: 5.0e-4
