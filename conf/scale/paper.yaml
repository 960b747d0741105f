# @package _global_
# Paper scale (GPU): image size, model size and data sizes as in the paper.
scale_name: paper
simulator:
  resolution: 224
