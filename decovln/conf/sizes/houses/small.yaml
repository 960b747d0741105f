resolution: 64
num_train_scenes: 50
num_val_unseen_scenes: 20  # held-out houses a world: a verdict's interval covers houses too (decovln/core/evidence.py)
