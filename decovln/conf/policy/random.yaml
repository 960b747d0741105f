name: random
seed: ${seed}
chunk_size: 4
# weights of [STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT]
probabilities: [0.25, 0.25, 0.25, 0.25]
