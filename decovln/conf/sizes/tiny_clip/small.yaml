patch_size: 16             # 16 tokens per 64 px frame (the vlm's vision tower starts from it)
depth_weight: 1.0          # patch tokens learn depth (8x8 cells with depth_cells 2)
pretrain:
  frames_per_scene: 100
  val_frames_per_scene: 40
  epochs: 10
