# Corrective fine-tuning (task=ecf): collection of correction data and the fine-tuning mixture.
defaults:
  - _self_
  - /sizes/ecf@_here_: ${scale}   # per-scale numbers: conf/sizes/ecf/<scale>.yaml

split: train
budget: 180000            # state-action pairs per method (all DAgger rounds together); paper: 180K / 240K
round_episodes: 64        # episodes per collection round; the budget is checked between rounds
max_pairs_per_episode: null  # an episode ends once it has given this many pairs (null: no cap)
num_envs: 4               # simulators per worker = policy batch
num_workers: 2            # rollout processes
forward_noise: 0.0        # action noise off during ECF collection (paper); visual augmentation stays
turn_noise: 0.0           #   on in training (ecf.data.augment), except on a frozen tower's cached features (as in SFT)
stats_tau: 3.0            # trust region of the statistics when the strategy has no tau (dagger)
stats_on_path_tolerance: 0.0
mix:                      # samples per correction pair in the fine-tuning set
  replay: 0.5             # replayed SFT demo chunks (ChunkSamples over the demos artifact)
  vlqa: 0.25              # visual-language QA frames (against forgetting)
vlqa_frames_per_scene: 200
probe_samples: 64         # fixed mixture samples whose loss is reported before / after fine-tuning
trainer: {}               # Lightning options of the fine-tuning that differ from the trainer group
optim: ${sft.optim}
lr_scale: 1.0             # ECF's learning rates (optim.lr_lm, optim.lr_vision) as a share of those of optim
data:
  batch_size: ${sft.data.batch_size}
  num_workers: 0
  augment: true           # the paper's visual randomisation
resume: true
