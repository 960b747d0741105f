# A small CLIP (transformers CLIPModel) with a BPE tokenizer, both trained here (task=pretrain_encoder).
defaults:
  - _self_
  - /sizes/tiny_clip@_here_: ${scale}   # per-scale numbers: conf/sizes/tiny_clip/<scale>.yaml

name: tiny_clip
image_size: ${simulator.resolution}
patch_size: 8
hidden_size: 128
num_layers: 3
num_heads: 4
embed_dim: 128
vocab_size: 1000
max_text_length: 48
seed: ${seed}
batch_size: 256          # encoding batch
device: cpu
# Dense depth supervision of the image tower: a linear head on the last-layer patch tokens predicts
# log1p of the mean depth (metres) of depth_cells x depth_cells cells of every patch, L1 loss.
depth_weight: 0.0        # weight of the depth loss beside the contrastive one (0: contrastive only, no head)
depth_cells: 2           # depth cells per patch side (must divide patch_size)
pretrain:
  frames_per_scene: 100      # (frame, caption) pairs rendered per train scene
  val_frames_per_scene: 40   # retrieval frames per val_unseen scene
  min_object_fraction: 0.01  # an object is in the caption if it covers this fraction of the image
  max_objects: 3
  epochs: 10
  batch_size: 128
  lr: 1.0e-3
  weight_decay: 0.05
  num_threads: 2
