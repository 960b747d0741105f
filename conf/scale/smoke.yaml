# @package _global_
# Tests: every stage in seconds. A scale only sets numbers; it never changes code paths.
scale_name: smoke
simulator:
  resolution: 32
  num_train_scenes: 3
  num_val_unseen_scenes: 2
dataset:
  num_episodes:
    train: 8
    val_seen: 4
    val_unseen: 4
trainer:
  max_epochs: 1
encoder:
  hidden_size: 32
  num_layers: 1
  num_heads: 2
  embed_dim: 32
  vocab_size: 400
  pretrain:
    frames_per_scene: 8
    val_frames_per_scene: 8
    epochs: 2
    batch_size: 32
policy:
  image_size: 32
  patch_size: 8
  vision_hidden: 32
  vision_layers: 1
  vision_heads: 2
  text_hidden: 64
  text_layers: 2
  text_heads: 2
  text_kv_heads: 1
  tokenizer_vocab_size: 400
