# The paper's size: a 7B LLaVA-Video-family checkpoint (SigLIP-so400m + Qwen2-7B) in transformers
# format, through the same `vlm` plugin. GPU only (about 16 GB in bf16 for inference).
# lmms-lab/LLaVA-Video-7B-Qwen2 ships in the LLaVA-NeXT repo's format; convert it to a transformers
# LlavaOnevision checkpoint (transformers' convert_llava_onevision_weights_to_hf.py) and put its
# directory here, or use the converted base model below (LLaVA-Video-7B is fine-tuned from it).
name: vlm
pretrained: llava-hf/llava-onevision-qwen2-7b-ov-hf
vocabulary: words
pool: 2                  # 27x27 -> 14x14 tokens per memory frame, as LLaVA-Video's 2-D pooling
image_mean: [0.5, 0.5, 0.5]
image_std: [0.5, 0.5, 0.5]
dtype: bfloat16
device: auto
seed: ${train_seed}
