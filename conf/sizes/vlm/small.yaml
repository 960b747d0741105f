# A 3-layer LM; the vision tower comes from the encoder (64 px, 16 px patches: 16 tokens per frame),
# memory frames pooled to 4 tokens: ~0.45 s per batch of 16 on 2 cores. Symbols: one token per action,
# so every answer token is a decision (the words' extra tokens are forced and dilute the loss 4x).
image_size: 64
patch_size: 16
pool: 2
vocabulary: symbols
text_hidden: 192
text_layers: 3
