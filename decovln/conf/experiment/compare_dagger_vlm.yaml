# @package _global_
# The paper's comparison of correction strategies (table compare_dagger) on the paper's own policy:
# the VLM with AMR memory, fine-tuned as the main table's vlm + AMR row. B = 1,000 pairs, small's
# correction budget (ecf.budget, the main table's AMR + CF row), and 4/3 B = 1,333 (scaled down from
# the paper's 180K and 240K, as compare_dagger scales them for seq2seq); every row fine-tunes that
# one SFT checkpoint for one pass over its pairs, replayed demo chunks and VL questions (the scale's
# ecf.mix), so the trust-region row is the main table's AMR + CF.
# compare_dagger runs the same rows on the seq2seq reference.
#   python -m decovln +experiment=compare_dagger_vlm -m        # test worlds 100-104: one table
defaults:
  - override /policy: vlm
  - override /memory: amr
  - override /task: table

experiment_name: compare_dagger_vlm

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)

task:
  baseline: SFT
  rows:
    SFT: []
    trust region (tau = 3 m) at B: [correction=trust_region]
    DAgger (p = 0.75, 3 rounds) at B: [correction=dagger]
    DAgger (p = 0.75, 3 rounds) at 4/3 B: [correction=dagger, ecf.budget=1333]
    expert states at B (beta = 1): [correction=dagger, correction.p=1.0, correction.iterations=1]

report:
  baseline: SFT
  paper_source: "tab:compare_dagger (R2R Val-Unseen; B = 180K pairs, 4/3 B = 240K)"
  paper:
    r2r_style:
      SFT: {ne: 5.50, os: 57.9, sr: 50.9, spl: 46.1}
      trust region (tau = 3 m) at B: {ne: 5.01, os: 63.5, sr: 56.3, spl: 50.5}
      "DAgger (p = 0.75, 3 rounds) at B": {ne: 5.32, os: 62.1, sr: 54.8, spl: 49.6}
      "DAgger (p = 0.75, 3 rounds) at 4/3 B": {ne: 5.11, os: 63.8, sr: 56.0, spl: 50.3}
  claims:
    - {claim: "trust region > SFT on SR", row: trust region (tau = 3 m) at B, than: SFT, metric: sr}
    - {claim: "trust region > DAgger at the same budget B on SR", row: trust region (tau = 3 m) at B, than: "DAgger (p = 0.75, 3 rounds) at B", metric: sr}
    - {claim: "trust region at B > DAgger at 4/3 B on SR", row: trust region (tau = 3 m) at B, than: "DAgger (p = 0.75, 3 rounds) at 4/3 B", metric: sr}

hydra:
  sweeper:
    params:
      seed: range(100,105)  # 5 test worlds (decovln/core/protocol.py: seeds >= 100; no recipe choice has seen them)
