# @package _global_
# The paper's trust-region threshold ablation (tab:cft, Val-Unseen of R2R and RxR): ECF with
# tau = 1 / 3 / 6 m, each fine-tuned from the one cached SFT checkpoint (vlm + AMR) of its dataset
# and seed at the same ecf.budget, evaluated on eval.split; one job per tau, dataset and seed, each
# row's SR and SPL difference from tau = 3 m (the paper's default), paired by episode and seed.
#   python -m decovln +experiment=ablation_tau -m          # 3 tau x 2 datasets x test worlds 100-104: one table
defaults:
  - override /memory: amr
  - override /correction: trust_region
  - override /task: eval

experiment_name: ablation_tau

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)

report:
  baseline: tau = 3 m
  labels:
    correction.tau=1.0: tau = 1 m
    correction.tau=3.0: tau = 3 m
    correction.tau=6.0: tau = 6 m
  paper_source: "tab:cft (Val-Unseen)"
  paper:
    r2r_style:
      tau = 1 m: {ne: 5.32, sr: 53.7, spl: 48.1}
      tau = 3 m: {ne: 5.01, sr: 56.1, spl: 50.5}
      tau = 6 m: {ne: 5.12, sr: 55.9, spl: 50.2}
    rxr_style:
      tau = 1 m: {ne: 5.98, sr: 52.3, spl: 45.5}
      tau = 3 m: {ne: 5.73, sr: 54.2, spl: 46.3}
      tau = 6 m: {ne: 5.71, sr: 54.3, spl: 46.2}
  claims:
    - {claim: "a too small region is too conservative: tau = 3 m > tau = 1 m on SR", row: tau = 3 m, than: tau = 1 m, metric: sr}
    - {claim: "a too large region adds low-quality corrections: tau = 3 m > tau = 6 m on SR", row: tau = 3 m, than: tau = 6 m, metric: sr}

hydra:
  sweeper:
    params:
      correction.tau: 1.0,3.0,6.0
      dataset: r2r_style,rxr_style
      seed: range(100,105)  # 5 test worlds (decovln/core/protocol.py: seeds >= 100; no recipe choice has seen them)
