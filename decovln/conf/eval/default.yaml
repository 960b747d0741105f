# Evaluation (task=eval): rollouts through the one loop, per-episode JSONL, metrics with 95 % CI.
split: val_unseen         # val_seen | val_unseen | long_horizon
num_episodes: null        # null: the whole split
shard: 0/1                # i/n: this job runs episodes i, i+n, ...; shards merge when all are done
num_envs: 4
num_workers: 2
maps: 4                   # top-down maps and videos of the first N episodes (of each shard)
video: mp4                # mp4 | gif | null: each mapped episode's agent view beside its top-down map
step_limit_factor: 3.0    # episodes end after this multiple of the split's longest expert trajectory (null: simulator's max_steps)
action_steps: null        # execute the first N actions of each chunk, then decide again (receding horizon); null: all
ablate: null              # closed-loop input ablation: frames | memory | history | instruction (null: none)
checkpoint: null          # a trained policy folder to evaluate instead of the pipeline's SFT artifact
