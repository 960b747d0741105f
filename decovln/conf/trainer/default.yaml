# Lightning Trainer options (passed through). `trainer=ddp` for several GPUs or nodes.
accelerator: auto
devices: 1
num_nodes: 1
strategy: auto
precision: 32-true
max_epochs: 10
max_steps: -1
gradient_clip_val: 1.0
accumulate_grad_batches: 1
log_every_n_steps: 10
enable_progress_bar: true
