# Memory strip for one val_unseen episode: the chosen frames of task.baseline and of memory=<name>.
name: memory_demo
split: val_unseen
episode_index: 0
candidates: 5        # the longest of episodes [episode_index, episode_index + candidates) is shown
baseline: uniform
max_frames: 400
