# The composed configuration of `python -m decovln`. One group per plugin family; `scale` sets
# sizes only; an experiment (`+experiment=<name>`: conf/experiment/, `# @package _global_`) is
# appended to this list, so it comes last and wins.
defaults:
  - decovln_schema
  - simulator: houses
  - dataset: r2r_style
  - encoder: tiny_clip
  - memory: amr
  - policy: vlm
  - expert: shortest_path
  - correction: none
  - task: pipeline
  - logger: wandb
  - trainer: default
  - plan: default
  - collect: default
  - sft: default
  - eval: default
  - ecf: default
  - serve: default
  - robot: default
  - scale: small
  - _self_

seed: 0                    # the world: houses, episodes, encoder, demos (and, by default, training)
train_seed: ${seed}        # what training and correction draw only: initialisation, sample order, correction rollouts'
                           #   DART noise and order; a sweep of it reuses the world's cached artifacts
experiment_name: default

paths:
  runs: runs
  cache: ${paths.runs}/cache

hydra:
  callbacks:
    run_folders:    # a paths.runs, paths.cache or Hydra output folder that cannot be written stops the run (exit 2)
      _target_: decovln.pipeline.folders.RunFolders
    sweep_report:   # every multirun ends with the table of its sweep directory (task=report does the same)
      _target_: decovln.pipeline.report.callback.SweepReport
  job:
    chdir: false
    config:
      override_dirname:   # a job folder's name: its overrides, without paths (a path would nest folders)
        exclude_keys: [paths.runs, paths.cache, sweep, eval.checkpoint]
  run:
    dir: ${paths.runs}/${task.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: ${paths.runs}/multirun/${experiment_name}/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
