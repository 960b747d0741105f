budget: 2000
round_episodes: 16
vlqa_frames_per_scene: 20
probe_samples: 64
