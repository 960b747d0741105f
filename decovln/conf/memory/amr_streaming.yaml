# AMR "pre-hoc" filtering: each frame admitted / swapped against a K-slot memory, bounded storage.
name: amr_streaming
k: 8
lambda_r: 0.5
w_v: 0.5
eps: 1.0e-6
recent_window: 4
