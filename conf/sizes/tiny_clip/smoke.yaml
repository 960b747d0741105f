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
