# Supervised fine-tuning on expert demos (task=sft). Epochs and devices: the `trainer` group.
optim:
  lr_lm: 1.0e-3            # paper: 2e-5 for the 7B LM + projector; tiny models need larger steps
  lr_vision: 2.5e-4        # paper: 5e-6 for the vision tower
  freeze_vision: false     # true: the vision tower gets no gradients and no optimizer group
  weight_decay: 0.01
  warmup_ratio: 0.05
  min_lr_ratio: 0.1
data:
  batch_size: 16
  num_workers: 0           # DataLoader workers
  augment: true            # the paper's augmentation table, training only
inflection_weight: 1.0     # VLN-CE's loss weight on actions that differ from the previous one (1 = off; VLN-CE: 3.2)
val_fraction: 0.1          # share of the demos' houses held out (whole houses) for validation and the input ablation
select_episodes: 0         # N > 0: a policy that starts from pretrained weights rolls out its starting and its fine-tuned
                           #   weights on up to N train episodes of the held-out houses (all they hold, if fewer) and keeps
                           #   the one with the higher SR (tie: fine-tuned); 0: keep the fine-tuned weights
sample_stride: 4           # a training sample every N steps of a demo (4: the chunk boundaries the loop decides at)
sequence_batch_size: 2     # episodes per batch for a policy that trains on stream-packed sequences (each holds a
                           #   decision at every expert step: ~45 at small scale); data.batch_size counts samples otherwise
resume: true               # continue from the last checkpoint of an interrupted run
