# @package _global_
# The paper's comparison with StreamVLN (tab:compare_streamvln, Val-Unseen of R2R and RxR): the VLM
# with StreamVLN's slow memory (uniform sampling, RGB), with its voxel pruning (RGB-D), with AMR (RGB;
# eq. 1 over every past frame), with streaming AMR (RGB; frames admitted to a K-slot bank as they
# arrive, the bounded memory of the paper's "comparative advantages") and with AMR + CF (RGB,
# DecoVLN, the paper's "Ours"), on both datasets. Beside the metrics: the memory each episode held at
# its peak (the strategy's own bytes plus the frames the loop holds for it) and the memory selection
# time per decision. Each row's SR and SPL difference from uniform, paired by episode and seed.
#   python -m decovln +experiment=compare_streamvln -m      # both datasets x test worlds 100-104: one table
defaults:
  - override /policy: vlm
  - override /task: table

experiment_name: compare_streamvln

eval:
  num_episodes: null    # every episode of the split (val_unseen: 300 over 20 houses a world at scale=small)

task:
  baseline: uniform (RGB)
  rows:
    uniform (RGB): [memory=uniform]
    voxel pruning (RGB-D): [memory=voxel]
    AMR (RGB): [memory=amr]
    streaming AMR (RGB): [memory=amr_streaming]
    AMR + CF (RGB): [memory=amr, correction=trust_region]

report:
  baseline: uniform (RGB)
  metrics: [ne, os, sr, spl, ndtw, memory_bytes, select_ms]
  paper_source: "tab:compare_streamvln (Val-Unseen); StreamVLN RGB = uniform, RGB + Depth = voxel pruning, Ours = AMR + CF"
  paper:
    r2r_style:
      uniform (RGB): {ne: 5.10, os: 64.0, sr: 55.7, spl: 50.9}
      voxel pruning (RGB-D): {ne: 4.98, os: 64.2, sr: 56.9, spl: 51.9}
      AMR + CF (RGB): {ne: 5.01, os: 63.5, sr: 56.1, spl: 50.5}
    rxr_style:
      uniform (RGB): {ne: 6.16, sr: 51.8, spl: 45.0, ndtw: 62.1}
      voxel pruning (RGB-D): {ne: 6.22, sr: 52.9, spl: 46.0, ndtw: 61.9}
      AMR + CF (RGB): {ne: 5.73, sr: 54.2, spl: 46.3, ndtw: 63.5}
  claims:
    - {claim: "RGB-only DecoVLN > StreamVLN RGB-D on RxR SR", row: AMR + CF (RGB), than: voxel pruning (RGB-D), metric: sr, sections: [rxr_style]}
    - {claim: "DecoVLN > StreamVLN RGB on RxR SR", row: AMR + CF (RGB), than: uniform (RGB), metric: sr, sections: [rxr_style]}
    - {claim: "a memory bank refined as frames arrive holds less than the stored observation stream", row: streaming AMR (RGB), than: uniform (RGB), metric: memory_bytes}

hydra:
  sweeper:
    params:
      dataset: r2r_style,rxr_style
      seed: range(100,105)  # 5 test worlds (decovln/core/protocol.py: seeds >= 100; no recipe choice has seen them)
