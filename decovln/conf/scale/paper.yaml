# @package _global_
# Paper scale (GPU): image size, model size and data sizes as in the paper.
# Plugin sizes: conf/sizes/<plugin>/paper.yaml.
scale_name: paper
