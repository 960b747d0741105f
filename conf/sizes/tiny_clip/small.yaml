pretrain:
  frames_per_scene: 100
  val_frames_per_scene: 40
  epochs: 10
