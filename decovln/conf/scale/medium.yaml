# @package _global_
# For users with more time: at most 2 hours on a 2-core CPU. The small preset with twice the train
# houses and demos (conf/sizes/<plugin>/medium.yaml) and two passes of VLM fine-tuning instead of one;
# the same models (the VLM still fine-tunes the packaged base), the same val_unseen episodes per seed.
defaults:
  - small
  - _self_
scale_name: medium
trainer:
  max_epochs: 2
