# Lightning Trainer options (passed through, but for `strategy: fsdp` and `activation_checkpointing`:
# decovln/pipeline/training/strategy.py). `trainer=ddp` or `trainer=fsdp` for several GPUs or nodes.
accelerator: auto
devices: 1
num_nodes: 1
strategy: auto               # auto | ddp (a replica per process) | fsdp (sharded: FSDP2) | another Lightning strategy name
precision: 32-true           # 32-true | auto: bf16-mixed where the device computes bfloat16 natively (a CPU with
                             #   AVX512-BF16/AMX, a bf16 GPU), else 32-true (not the default: on the 2-core AVX512-BF16
                             #   CPU the main job's SFTs were no faster under it, seq2seq's 1.44x slower; docs/benchmarks.md)
                             #   | bf16-mixed, 16-mixed (float32 master weights, 16-bit compute) | bf16-true, 16-true
activation_checkpointing: false  # true: recompute each layer's activations in the backward pass (less memory, ~1/3 more compute)
max_epochs: 10               # passes over the training set (>= 1); -1: no epoch limit, training stops at max_steps
max_steps: -1                # optimiser steps to stop at (>= 1); -1: no step limit (max_epochs ends training)
gradient_clip_val: 1.0
accumulate_grad_batches: 1
log_every_n_steps: 10
enable_progress_bar: true
