resolution: 32
num_train_scenes: 3
num_val_unseen_scenes: 2
