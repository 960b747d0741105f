# Supervised fine-tuning on expert demos (task=sft). Trainer options: the `trainer` group.
batch_size: 16
lr_lm: 5.0e-4             # paper: 2e-5 (7B model); tiny models need larger steps
lr_vision: 2.0e-4         # paper: 5e-6; null freezes the vision tower
weight_decay: 0.01
warmup_steps: 50
augment: true             # the paper's augmentation table, training only
val_fraction: 0.05
num_workers: 0            # DataLoader workers
resume: true              # continue from the last checkpoint of an interrupted run
