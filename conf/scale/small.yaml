# @package _global_
# The default main job: minutes on a 2-core CPU.
scale_name: small
simulator:
  resolution: 64
