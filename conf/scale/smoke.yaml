# @package _global_
# Tests: every stage in seconds. A scale only sets numbers; it never changes code paths.
scale_name: smoke
simulator:
  resolution: 32
trainer:
  max_epochs: 1
