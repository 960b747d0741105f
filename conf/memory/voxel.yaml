# StreamVLN slow memory with voxel pruning (RGB-D): uniform K frames, newest token per voxel.
name: voxel
k: 8
voxel_size: 0.5
patch_grid: 8                            # 8x8 patch tokens (64 px image, 8 px patches)
hfov: ${simulator.hfov}
camera_height: ${simulator.camera_height}
max_depth: 10.0
recent_window: 4
