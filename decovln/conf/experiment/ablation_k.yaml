# @package _global_
# The paper's memory-size ablation (k_param, left): K = 2 / 4 / 8 / 12 historical frames chosen by
# AMR, no CF; each row's SR and SPL difference from K = 8 (the default), paired by episode.
#   python -m decovln +experiment=ablation_k -m            # both datasets x seeds 0, 1, 2
defaults:
  - override /policy: vlm
  - override /memory: amr
  - override /task: table

experiment_name: ablation_k

task:
  baseline: K = 8
  rows:
    K = 2: [memory.k=2]
    K = 4: [memory.k=4]
    K = 8: [memory.k=8]
    K = 12: [memory.k=12]

hydra:
  sweeper:
    params:
      dataset: r2r_style,rxr_style
      seed: 0,1,2
