budget: 40
round_episodes: 4
vlqa_frames_per_scene: 4
probe_samples: 16
