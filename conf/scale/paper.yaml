# @package _global_
# Paper scale (GPU): image size, model size and data sizes as in the paper.
scale_name: paper
simulator:
  resolution: 224
  num_train_scenes: 61  # as MP3D's R2R-CE train scenes
  num_val_unseen_scenes: 11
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
policy:
  # a from-scratch vlm of Qwen2-0.5B's text size; policy=llava_video_7b loads the paper's 7B model
  image_size: 224
  patch_size: 14
  vision_hidden: 768
  vision_layers: 12
  vision_heads: 12
  text_hidden: 896
  text_layers: 24
  text_heads: 14
  text_kv_heads: 2
  tokenizer_vocab_size: 8000
  pool: 2
  dtype: bfloat16
