# @package _global_
# The paper's comparison of correction strategies (table compare_dagger, 180K against 240K pairs),
# scaled down: SFT, then trust region and DAgger at the same budget B, DAgger at 4/3 B, and a
# control with B pairs from the expert's own states (DAgger with beta = 1: more demos, no policy
# states). Every row fine-tunes the one SFT checkpoint on its pairs plus replayed demos; the table
# gives each row's SR and SPL difference from SFT, paired by episode and seed.
# The policy is the seq2seq reference, the small-scale policy that navigates (it trains on whole
# correction episodes, the pairs' steps labelled, and answers no VL questions).
#   python -m decovln +experiment=compare_dagger -m        # test worlds 100-104: one table
defaults:
  - override /policy: seq2seq
  - override /memory: recent
  - override /task: table

experiment_name: compare_dagger

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)

trainer:
  max_epochs: 20            # SFT of the reference (as its main-table row)
ecf:
  budget: 5000              # B: correction pairs per method
  max_pairs_per_episode: 20  # DAgger labels every step, so with the cap it sees only each episode's first 20
  mix:
    replay: 2.0             # two replayed demo episodes per correction episode
    vlqa: 0.0
  trainer:
    max_epochs: 3
  lr_scale: 1.0             # the SFT's own rates (as these rows were measured; the VLM's CF at small uses 0.25)

task:
  baseline: SFT
  rows:
    SFT: []
    trust region (tau = 3 m) at B: [correction=trust_region]
    DAgger (p = 0.75, 3 rounds) at B: [correction=dagger]
    DAgger (p = 0.75, 3 rounds) at 4/3 B: [correction=dagger, ecf.budget=6667]
    expert states at B (beta = 1): [correction=dagger, correction.p=1.0, correction.iterations=1]
    trust region at B, no cap per episode: [correction=trust_region, ecf.max_pairs_per_episode=null]
    DAgger at B, no cap per episode: [correction=dagger, ecf.max_pairs_per_episode=null]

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
