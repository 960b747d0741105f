# @package _global_
# The default main job: minutes on a 2-core CPU. Plugin sizes: conf/sizes/<plugin>/small.yaml.
scale_name: small
trainer:
  max_epochs: 2
