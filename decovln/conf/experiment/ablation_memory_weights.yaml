# @package _global_
# The paper's AMR weight ablation (the right of fig:k_param, R2R Val-Unseen): relevance against
# redundancy (lambda_R) and visual against temporal redundancy (w_V, with w_T = 1 - w_V, so the w_V
# rows sweep w_T too), each swept around the default 0.5 with the other fixed, and uniform memory
# for reference; each row's SR and SPL difference from the default, paired by episode and seed, and
# SR against each weight as a figure (results.png). The paper gives no numbers for this figure.
#   python -m decovln +experiment=ablation_memory_weights -m     # test worlds 100-102: one table
defaults:
  - override /policy: vlm
  - override /memory: amr
  - override /task: table

experiment_name: ablation_memory_weights

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)

task:
  baseline: default (lambda_R = 0.5, w_V = 0.5)
  rows:
    uniform: [memory=uniform]
    lambda_R = 0.1: [memory.lambda_r=0.1]
    lambda_R = 0.3: [memory.lambda_r=0.3]
    default (lambda_R = 0.5, w_V = 0.5): []
    lambda_R = 0.7: [memory.lambda_r=0.7]
    lambda_R = 0.9: [memory.lambda_r=0.9]
    w_V = 0.1 (w_T = 0.9): [memory.w_v=0.1]
    w_V = 0.3 (w_T = 0.7): [memory.w_v=0.3]
    w_V = 0.7 (w_T = 0.3): [memory.w_v=0.7]
    w_V = 0.9 (w_T = 0.1): [memory.w_v=0.9]

report:
  baseline: default (lambda_R = 0.5, w_V = 0.5)
  paper_source: "fig:k_param (a figure without numbers in the text)"
  claims:
    - {claim: "AMR > uniform sampling on SR", row: "default (lambda_R = 0.5, w_V = 0.5)", than: uniform, metric: sr}
    - {claim: "lambda_R -> 1 (redundant context) hurts: default > lambda_R = 0.9 on SR", row: "default (lambda_R = 0.5, w_V = 0.5)", than: lambda_R = 0.9, metric: sr}
    - {claim: "a slightly larger w_V helps: w_V = 0.7 > default on SR", row: w_V = 0.7 (w_T = 0.3), than: "default (lambda_R = 0.5, w_V = 0.5)", metric: sr}
  figure:
    metric: sr
    reference: uniform
    panels:
      - title: SR against lambda_R (w_V = 0.5)
        xlabel: lambda_R
        x: {lambda_R = 0.1: 0.1, lambda_R = 0.3: 0.3, "default (lambda_R = 0.5, w_V = 0.5)": 0.5, lambda_R = 0.7: 0.7, lambda_R = 0.9: 0.9}
      - title: SR against w_V (w_T = 1 - w_V, lambda_R = 0.5)
        xlabel: w_V
        x: {w_V = 0.1 (w_T = 0.9): 0.1, w_V = 0.3 (w_T = 0.7): 0.3, "default (lambda_R = 0.5, w_V = 0.5)": 0.5, w_V = 0.7 (w_T = 0.3): 0.7, w_V = 0.9 (w_T = 0.1): 0.9}

hydra:
  sweeper:
    params:
      seed: range(100,103)  # 3 test worlds (decovln/core/protocol.py: seeds >= 100; no recipe choice has seen them)
