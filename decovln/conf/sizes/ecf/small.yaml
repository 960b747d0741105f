budget: 1000
round_episodes: 32
max_pairs_per_episode: 20   # without a cap 8 stalled episodes gave 1,000 pairs, 88 % of them 'turn left x4'
vlqa_frames_per_scene: 20
probe_samples: 64
trainer:
  max_epochs: 1           # one pass over the mixture, as SFT over the demos
