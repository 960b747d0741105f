# Adaptive Memory Refinement (paper eq. 1): greedy K picks over the pool of past frames.
name: amr
k: 8
lambda_r: 0.5      # relevance vs redundancy (not given by the paper; swept)
w_v: 0.5           # visual vs temporal redundancy, w_T = 1 - w_v (not given by the paper; swept)
eps: 1.0e-6
pool_size: null    # null = all past frames, else the most recent pool_size eligible frames
recent_window: 4   # the current frame and the 3 before it go to the policy, not the memory
