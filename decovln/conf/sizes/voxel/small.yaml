patch_grid: 4   # the vlm's token grid at small scale (64 px / 16 px)
