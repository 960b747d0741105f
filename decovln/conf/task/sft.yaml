# Supervised fine-tuning of the policy (options: the `sft` and `trainer` groups).
name: sft
