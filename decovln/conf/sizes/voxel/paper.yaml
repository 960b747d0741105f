patch_grid: 16  # the vlm's token grid at paper scale (224 px / 14 px)
