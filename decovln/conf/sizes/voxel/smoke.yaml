patch_grid: 4   # the vlm's token grid at smoke scale (32 px / 8 px)
