# @package _global_
# The paper's main table (main_results): the reference rows, the seq2seq reference, the VLM with
# uniform and AMR memory, AMR + CF, and the expert, each with its SR and SPL difference from
# forward-until-collision, paired by episode. One table per dataset and seed with -m.
#   python -m decovln +experiment=main_results            # r2r_style, seed 0 (the main job's table)
#   python -m decovln +experiment=main_results -m         # r2r_style and rxr_style x seeds 0, 1, 2
defaults:
  - override /task: pipeline

experiment_name: main_results

hydra:
  sweeper:
    params:
      dataset: r2r_style,rxr_style
      seed: 0,1,2
