budget: 180000
round_episodes: 256
vlqa_frames_per_scene: 500
probe_samples: 256
