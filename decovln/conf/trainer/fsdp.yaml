# Sharded data parallel (the paper scale's trainer): parameters, gradients and AdamW state split over the
# GPUs (FSDP2, torch's fully_shard, through Lightning's ModelParallelStrategy: each decoder and vision-encoder
# layer one unit), activations recomputed per layer, bf16 compute over float32 master weights; training
# checkpoints are sharded (a folder per checkpoint, a file per rank), the trained weights gathered to rank 0.
# `python -m decovln task=plan trainer=fsdp trainer.devices=8` prints its memory per GPU. On CPU (tests):
# `trainer=fsdp trainer.accelerator=cpu trainer.devices=2 trainer.precision=32-true` runs over gloo.
defaults:
  - default
  - _self_
accelerator: gpu
devices: -1
strategy: fsdp
precision: bf16-mixed
activation_checkpointing: true
