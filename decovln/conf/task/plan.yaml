# The memory plan of training the configured policy, from its config alone (no weights, no download):
# parameters per module, tokens of one training sample, per-GPU memory under DDP and FSDP, e.g.
#   python -m decovln task=plan scale=paper policy=llava_video_7b trainer=fsdp trainer.devices=8
name: plan
