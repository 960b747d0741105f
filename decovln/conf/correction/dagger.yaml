# VLN-CE DAgger: beta = p^i expert/policy mixing per step in rounds i = 1..iterations, every visited
# state labelled, rounds aggregated, retrained between rounds. p = 0: StreamVLN's setting.
name: dagger
p: 0.75
iterations: 3
seed: ${train_seed}
