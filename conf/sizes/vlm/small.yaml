image_size: 64
patch_size: 8
