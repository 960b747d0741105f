resolution: 64
num_train_scenes: 20
num_val_unseen_scenes: 6
