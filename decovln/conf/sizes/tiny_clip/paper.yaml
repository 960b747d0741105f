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
