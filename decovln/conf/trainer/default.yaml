# Lightning Trainer options (passed through). `trainer=ddp` for several GPUs or nodes.
accelerator: auto
devices: 1
num_nodes: 1
strategy: auto
precision: 32-true
max_epochs: 10               # passes over the training set (>= 1); -1: no epoch limit, training stops at max_steps
max_steps: -1                # optimiser steps to stop at (>= 1); -1: no step limit (max_epochs ends training)
gradient_clip_val: 1.0
accumulate_grad_batches: 1
log_every_n_steps: 10
enable_progress_bar: true
