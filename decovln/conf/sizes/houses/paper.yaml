resolution: 224
num_train_scenes: 61       # as MP3D's R2R-CE train scenes
num_val_unseen_scenes: 11
