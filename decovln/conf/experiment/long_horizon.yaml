# @package _global_
# The paper's long-horizon evaluation (figure tra): uniform, AMR and AMR + CF on the long-horizon
# split (stitched episodes over 18 m), trained on the same train split as the other tables; each
# row's SR and SPL difference from uniform, paired by episode.
#   python -m decovln +experiment=long_horizon [-m]
defaults:
  - override /dataset: long_horizon
  - override /policy: vlm
  - override /task: table

experiment_name: long_horizon

eval:
  split: long_horizon

task:
  baseline: uniform
  rows:
    uniform: [memory=uniform]
    AMR: [memory=amr]
    AMR + CF: [memory=amr, correction=trust_region]

hydra:
  sweeper:
    params:
      seed: 0,1,2
