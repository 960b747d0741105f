# A 3-layer LM; the vision tower comes from the encoder (64 px, 16 px patches: 16 tokens per frame),
# memory frames pooled to 4 tokens. Symbols: one token per action, in the answer and in the history of
# the last 32 executed actions (the policy knows what it has already done, as StreamVLN's dialogue).
# SFT starts from the packaged base (decovln/bases/vlm_small_contrast_05: this model after 12 stream-packed
# passes over 3,000 demos of 150 houses of another seed, with the inflection weight 3.2: vlm_small_weighted's
# 5, 5 more in vlm_small_weighted_10, then 2 with the counterfactual-instruction term at 0.5, which makes it
# read its instruction; `task=pretrain_policy task.base=vlm_small_contrast_05` rebuilds it from the packaged
# vlm_small_weighted_10), as the paper fine-tunes a pretrained VLM: the main job's 30 minutes buy one pass,
# and instruction use needs several (scale=small's sft.select_episodes keeps the base when the pass does
# worse on held-out houses).
# policy.pretrained=null trains from scratch (tokenizer and vision tower from this run's encoder).
# Stream-packed (policy.packing): one sequence per demo episode supervises a decision at every step.
pretrained: base:vlm_small_contrast_05
packing: true
image_size: 64
patch_size: 16
pool: 2
vocabulary: symbols
history: 32
text_hidden: 192
text_layers: 3
