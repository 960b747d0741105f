# @package _global_
# The paper's AMR weight ablation (k_param, right): relevance against redundancy (lambda_R) and
# visual against temporal redundancy (w_V, w_T = 1 - w_V), each swept around the default 0.5 with
# the other fixed; each row's SR and SPL difference from the default, paired by episode.
#   python -m decovln +experiment=ablation_memory_weights [-m]
defaults:
  - override /policy: vlm
  - override /memory: amr
  - override /task: table

experiment_name: ablation_memory_weights

task:
  baseline: default (lambda_R = 0.5, w_V = 0.5)
  rows:
    lambda_R = 0.1: [memory.lambda_r=0.1]
    lambda_R = 0.3: [memory.lambda_r=0.3]
    default (lambda_R = 0.5, w_V = 0.5): []
    lambda_R = 0.7: [memory.lambda_r=0.7]
    lambda_R = 0.9: [memory.lambda_r=0.9]
    w_V = 0.1 (w_T = 0.9): [memory.w_v=0.1]
    w_V = 0.3 (w_T = 0.7): [memory.w_v=0.3]
    w_V = 0.7 (w_T = 0.3): [memory.w_v=0.7]
    w_V = 0.9 (w_T = 0.1): [memory.w_v=0.9]

hydra:
  sweeper:
    params:
      seed: 0,1,2
