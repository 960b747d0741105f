hidden_size: 32
num_layers: 1
num_heads: 2
embed_dim: 32
vocab_size: 400
depth_weight: 1.0
depth_cells: 1             # one cell per 8 px patch
pretrain:
  frames_per_scene: 8
  val_frames_per_scene: 8
  epochs: 2
  batch_size: 32
