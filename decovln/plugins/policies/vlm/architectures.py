"""Checkpoints whose architecture is written out here, so that a plan needs no download.

``policy.pretrained`` stays the name a GPU user downloads; these configs only let the memory plan
(``VLMPolicy.model_shape``) build the same model on the meta device from the published sizes.
"""

from __future__ import annotations

from collections.abc import Callable


def llava_onevision_qwen2_7b():
    """``llava-hf/llava-onevision-qwen2-7b-ov-hf``, the base LLaVA-Video-7B is fine-tuned from:
    SigLIP-so400m-patch14-384 (hidden 1152, intermediate 4304, 16 heads, 384 px, 14 px patches; the
    checkpoint keeps 26 of its 27 layers, the feature layer LLaVA reads being the penultimate), a
    2-layer GELU projector and Qwen2-7B (hidden 3584, 28 layers, 28 heads, 4 key-value heads,
    intermediate 18944, vocabulary 152064, untied embeddings): 8.03 B parameters."""
    from transformers import LlavaOnevisionConfig, Qwen2Config, SiglipVisionConfig

    vision = SiglipVisionConfig(hidden_size=1152, intermediate_size=4304, num_hidden_layers=26, num_attention_heads=16,
                                image_size=384, patch_size=14, vision_use_head=False)
    text = Qwen2Config(vocab_size=152064, hidden_size=3584, intermediate_size=18944, num_hidden_layers=28,
                       num_attention_heads=28, num_key_value_heads=4, max_position_embeddings=32768, rope_theta=1e6,
                       rms_norm_eps=1e-6, tie_word_embeddings=False)
    return LlavaOnevisionConfig(vision_config=vision, text_config=text, vision_feature_select_strategy="full",
                                vision_feature_layer=-1, image_token_index=151646, video_token_index=151647,
                                tie_word_embeddings=False)


EMBEDDED: dict[str, Callable[[], object]] = {
    "llava-hf/llava-onevision-qwen2-7b-ov-hf": llava_onevision_qwen2_7b,
}
