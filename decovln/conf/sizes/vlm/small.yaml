# A 3-layer LM; the vision tower comes from the encoder (64 px, 16 px patches: 16 tokens per frame),
# memory frames pooled to 4 tokens. Symbols: one token per action, in the answer and in the history of
# the last 32 executed actions (the policy knows what it has already done, as StreamVLN's dialogue).
image_size: 64
patch_size: 16
pool: 2
vocabulary: symbols
history: 32
text_hidden: 192
text_layers: 3
