# @package _global_
# The paper's memory-size ablation (tab:k_param and the left of fig:k_param): K = 2 / 4 / 8 / 12
# historical frames chosen by AMR, no CF, on both datasets; each row's SR and SPL difference from
# K = 8 (the default), paired by episode and seed, and SR against K as a figure (results.png).
#   python -m decovln +experiment=ablation_k -m            # both datasets x test worlds 100-104: one table
defaults:
  - override /policy: vlm
  - override /memory: amr
  - override /task: table

experiment_name: ablation_k

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)

task:
  baseline: K = 8
  rows:
    K = 2: [memory.k=2]
    K = 4: [memory.k=4]
    K = 8: [memory.k=8]
    K = 12: [memory.k=12]

report:
  baseline: K = 8
  paper_source: "tab:k_param (Val-Unseen)"
  paper:
    r2r_style:
      K = 2: {ne: 6.01, sr: 41.9, spl: 39.8}
      K = 4: {ne: 5.92, sr: 45.5, spl: 42.2}
      K = 8: {ne: 5.50, sr: 50.9, spl: 46.1}
      K = 12: {ne: 5.56, sr: 50.7, spl: 45.8}
    rxr_style:
      K = 2: {ne: 7.09, sr: 38.7, spl: 36.5}
      K = 4: {ne: 6.92, sr: 43.8, spl: 41.5}
      K = 8: {ne: 6.53, sr: 49.2, spl: 45.2}
      K = 12: {ne: 6.50, sr: 49.5, spl: 45.1}
  claims:
    - {claim: "a longer memory up to K = 8 helps: K = 8 > K = 2 on SR", row: K = 8, than: K = 2, metric: sr}
    - {claim: "a longer memory up to K = 8 helps: K = 8 > K = 4 on SR", row: K = 8, than: K = 4, metric: sr}
  figure:
    metric: sr
    panels:
      - title: SR against the memory size K (AMR, no CF)
        xlabel: K
        x: {K = 2: 2, K = 4: 4, K = 8: 8, K = 12: 12}

hydra:
  sweeper:
    params:
      dataset: r2r_style,rxr_style
      seed: range(100,105)  # 5 test worlds (decovln/core/protocol.py: seeds >= 100; no recipe choice has seen them)
