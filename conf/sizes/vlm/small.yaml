# 16 visual tokens per frame (64 px, 16 px patches) and a 3-layer LM: ~0.5 s per batch of 16 on 2 cores
image_size: 64
patch_size: 16
text_hidden: 192
text_layers: 3
