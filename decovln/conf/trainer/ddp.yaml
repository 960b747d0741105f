# Multi-GPU / multi-node data parallel: e.g. `trainer=ddp trainer.devices=8 trainer.num_nodes=2`.
defaults:
  - default
  - _self_
accelerator: gpu
devices: -1
strategy: ddp
precision: bf16-mixed
