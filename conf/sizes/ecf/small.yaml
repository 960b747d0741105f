budget: 1000
round_episodes: 16
vlqa_frames_per_scene: 20
probe_samples: 64
trainer:
  max_epochs: 1           # one pass over the mixture, as SFT over the demos
