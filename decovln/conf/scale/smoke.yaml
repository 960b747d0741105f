# @package _global_
# Tests: every stage in seconds. A scale only sets numbers; it never changes code paths.
# Plugin sizes live beside it in conf/sizes/<plugin>/smoke.yaml (picked by the plugin's config).
scale_name: smoke
trainer:
  max_epochs: 1
eval:
  maps: 1       # one top-down map and mp4 per evaluation (each costs a second or two)
