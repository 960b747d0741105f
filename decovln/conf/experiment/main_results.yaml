# @package _global_
# The paper's main table (tab:main_results, Val-Unseen of R2R-CE and RxR-CE): the reference rows, the
# seq2seq reference (the paper's Seq2Seq, RGB-D), the VLM with uniform and with AMR memory, AMR + CF
# (DecoVLN) and the expert, each with its SR and SPL difference from forward-until-collision, paired
# by episode and seed. The table task's rows are the main job's (conf/task/pipeline.yaml).
#   python -m decovln +experiment=main_results            # r2r_style, seed 0 (the main job's table)
#   python -m decovln +experiment=main_results -m         # r2r_style and rxr_style x test worlds 100-109: one table
defaults:
  - override /task: pipeline

experiment_name: main_results

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)

report:
  baseline: forward-until-collision
  paper_source: "tab:main_results (Val-Unseen); the R2R vlm + uniform and vlm + AMR values from tab:module_abl"
  paper:
    r2r_style:
      seq2seq (RGB-D): {ne: 7.77, os: 37.0, sr: 25.0, spl: 22.0}
      vlm + uniform: {ne: 5.89, os: 51.7, sr: 47.3, spl: 43.9}
      vlm + AMR: {ne: 5.50, os: 57.9, sr: 50.9, spl: 46.1}
      AMR + CF: {ne: 5.01, os: 63.5, sr: 56.3, spl: 50.5}
    rxr_style:
      seq2seq (RGB-D): {ne: 12.10, sr: 13.9, spl: 11.9, ndtw: 30.8}
      AMR + CF: {ne: 5.73, sr: 54.2, spl: 46.3, ndtw: 63.5}
  claims:
    - {claim: "DecoVLN (AMR + CF) > Seq2Seq on SR", row: AMR + CF, than: seq2seq (RGB-D), metric: sr}
    - {claim: "DecoVLN (AMR + CF) > Seq2Seq on SPL", row: AMR + CF, than: seq2seq (RGB-D), metric: spl}
    - {claim: "DecoVLN (AMR + CF) > uniform history sampling on SR", row: AMR + CF, than: vlm + uniform, metric: sr}
    - {claim: "AMR > uniform history sampling on SR", row: vlm + AMR, than: vlm + uniform, metric: sr}

hydra:
  sweeper:
    params:
      dataset: r2r_style,rxr_style
      seed: range(100,110)  # 10 test worlds (decovln/core/protocol.py: seeds >= 100; no recipe choice has seen them)
