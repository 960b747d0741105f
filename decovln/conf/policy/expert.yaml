# The oracle (upper bound). noise > 0: DART-style perturbations (used by task=collect through collect.noise).
name: expert
noise: 0.0          # probability per decision of a random move instead of the expert's action
noise_length: 1     # a perturbation repeats its move 1..noise_length times
seed: ${seed}
