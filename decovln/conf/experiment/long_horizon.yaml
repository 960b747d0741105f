# @package _global_
# The paper's long-horizon evaluation (fig:tra): uniform, AMR and AMR + CF on the long-horizon split
# (stitched episodes over 18 m), trained on the same train split as the other tables; each row's SR
# and SPL difference from uniform, paired by episode and seed, and SR against four equal-count bins
# of the reference path length as a figure (results.png). The paper's figure gives no numbers.
#   python -m decovln +experiment=long_horizon -m          # test worlds 100-104: one table
defaults:
  - override /dataset: long_horizon
  - override /policy: vlm
  - override /task: table

experiment_name: long_horizon

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)
  split: long_horizon

# A stitched path may double back along itself: the expert picks the path segment that agrees with
# its heading (not merely the nearest), and passes each waypoint closer, so that it walks the
# stitched reference in order (within 5 % of its length on every episode: tests/datasets)
expert:
  heading_weight: 1.0
  waypoint_radius: 0.4

task:
  baseline: uniform
  rows:
    uniform: [memory=uniform]
    AMR: [memory=amr]
    AMR + CF: [memory=amr, correction=trust_region]

report:
  baseline: uniform
  paper_source: "fig:tra (a figure without numbers in the text)"
  claims:
    - {claim: "AMR mitigates forgetting over long horizons: AMR > uniform on SR", row: AMR, than: uniform, metric: sr}
    - {claim: "CF mitigates compounding errors over long horizons: AMR + CF > AMR on SR", row: AMR + CF, than: AMR, metric: sr}
  figure:
    metric: sr
    panels:
      - title: SR against the reference path length
        xlabel: reference path length (m)
        bins: 4

hydra:
  sweeper:
    params:
      seed: range(100,105)  # 5 test worlds (decovln/core/protocol.py: seeds >= 100; no recipe choice has seen them)
