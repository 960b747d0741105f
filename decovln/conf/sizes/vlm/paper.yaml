# a from-scratch vlm of Qwen2-0.5B's text size; policy=llava_video_7b loads the paper's 7B model
image_size: 224
patch_size: 14
vision_hidden: 768
vision_layers: 12
vision_heads: 12
text_hidden: 896
text_layers: 24
text_heads: 14
text_kv_heads: 2
tokenizer_vocab_size: 8000
pool: 2
packing: false           # the paper's per-decision prompt
dtype: bfloat16
