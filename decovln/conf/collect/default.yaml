# Expert demonstrations (task=collect): expert rollouts on the train split with stochastic steps.
split: train
num_episodes: null        # null: every episode of the split
num_envs: 4               # simulators per worker = policy batch
num_workers: 2            # rollout processes
forward_noise: 0.05       # stochastic steps: std of the forward distance (m)
turn_noise: 2.0           # std of the turn angle (degrees)
only_successful: true     # keep demos whose expert reached the goal despite the noise
noise: 0.0                # DART: probability per step that the expert executes a random move instead
noise_length: 1           #   (repeated 1..noise_length times); its labels are recorded, the moves are not trained on
