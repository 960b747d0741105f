resolution: 64
num_train_scenes: 50
num_val_unseen_scenes: 6
