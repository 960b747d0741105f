# @package _global_
# The paper's module ablation (tab:module_abl, R2R Val-Unseen): AMR x CF on and off for the VLM,
# including uniform + CF, which the paper leaves out; each row's SR and SPL difference from uniform
# memory without CF, paired by episode and seed.
#   python -m decovln +experiment=ablation_modules -m        # test worlds 100-109: one table
defaults:
  - override /policy: vlm
  - override /task: table

experiment_name: ablation_modules

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)

task:
  baseline: uniform
  rows:
    uniform: [memory=uniform]
    AMR: [memory=amr]
    uniform + CF: [memory=uniform, correction=trust_region]
    AMR + CF: [memory=amr, correction=trust_region]

report:
  baseline: uniform
  paper_source: "tab:module_abl (R2R Val-Unseen)"
  paper:
    r2r_style:
      uniform: {ne: 5.89, os: 51.7, sr: 47.3, spl: 43.9}
      AMR: {ne: 5.50, os: 57.9, sr: 50.9, spl: 46.1}
      AMR + CF: {ne: 5.01, os: 63.5, sr: 56.3, spl: 50.5}
  claims:
    - {claim: "AMR > uniform on SR", row: AMR, than: uniform, metric: sr}
    - {claim: "AMR > uniform on SPL", row: AMR, than: uniform, metric: spl}
    - {claim: "corrective fine-tuning helps AMR: AMR + CF > AMR on SR", row: AMR + CF, than: AMR, metric: sr}
    - {claim: "AMR + CF > uniform on SR", row: AMR + CF, than: uniform, metric: sr}
    - {claim: "AMR + CF < uniform on NE", row: AMR + CF, than: uniform, metric: ne}

hydra:
  sweeper:
    params:
      seed: range(100,110)  # 10 test worlds (decovln/core/protocol.py: seeds >= 100; no recipe choice has seen them)
