# the vlm's token grid at small scale (64 px / 16 px); the vlm pools a memory frame to 2 x 2 tokens and
# keeps a pooled token if any of its patches is kept (python -m decovln.tools.voxel_pruning --runs <runs>
# measures both shares: 21.5 % pruned at this grid, 5.3 % of the pooled tokens, on r2r_style seed 0)
patch_grid: 4
