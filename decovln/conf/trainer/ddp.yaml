# Data parallel, a whole replica per GPU (weights, gradients and AdamW state: 16 bytes a parameter under
# bf16-mixed): for models that fit one GPU; `trainer=fsdp` shards them. E.g. `trainer=ddp trainer.devices=8
# trainer.num_nodes=2`; on CPU (tests) `trainer=ddp trainer.accelerator=cpu trainer.devices=2` runs over gloo.
defaults:
  - default
  - _self_
accelerator: gpu
devices: -1
strategy: ddp
precision: bf16-mixed
