# @package _global_
# The paper's module ablation (module_abl): AMR x CF on and off for the VLM, including uniform + CF,
# which the paper leaves out; each row's SR and SPL difference from uniform memory without CF,
# paired by episode.
#   python -m decovln +experiment=ablation_modules [-m]
defaults:
  - override /policy: vlm
  - override /task: table

experiment_name: ablation_modules

task:
  baseline: uniform
  rows:
    uniform: [memory=uniform]
    AMR: [memory=amr]
    uniform + CF: [memory=uniform, correction=trust_region]
    AMR + CF: [memory=amr, correction=trust_region]

hydra:
  sweeper:
    params:
      seed: 0,1,2
