# @package _global_
# The paper's trust-region threshold ablation: ECF with tau = 1 / 3 / 6 m, each fine-tuned from the
# one cached SFT checkpoint (vlm + AMR) at the same ecf.budget, evaluated on eval.split.
#   python -m decovln +experiment=ablation_tau -m
defaults:
  - override /memory: amr
  - override /correction: trust_region
  - override /task: eval

experiment_name: ablation_tau

hydra:
  sweeper:
    params:
      correction.tau: 1.0,3.0,6.0
