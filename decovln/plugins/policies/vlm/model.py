"""Building the ``vlm`` policy's transformers model: a fresh tiny LLaVA (SigLIP or a pretrained
CLIP/SigLIP tower + Qwen2), a pretrained LLaVA-family checkpoint, or a packaged base."""

from __future__ import annotations

import re
from typing import Any

import torch

from decovln.core.bases import base_key, base_name
from decovln.plugins.policies.vlm.prompt import SPECIAL_TOKENS

# vision tower families vision_init accepts -> LLaVA feature select strategy ("full" keeps CLIP's CLS
# token, the one its contrastive loss trains, as the frame's first token; SigLIP has none)
VISION_TOWERS = {"clip_vision_model": "full", "siglip_vision_model": "full"}
CLS_TOWERS = ("clip_vision_model",)


def vision_config(image_size: int, patch_size: int, hidden: int, layers: int, heads: int):
    """A fresh SigLIP vision tower config (no head: LLaVA reads the patch tokens)."""
    from transformers import SiglipVisionConfig

    if image_size % patch_size:
        raise ValueError(f"policy 'vlm': image_size={image_size} must be a multiple of patch_size={patch_size}")
    return SiglipVisionConfig(
        image_size=image_size, patch_size=patch_size, hidden_size=hidden, num_hidden_layers=layers,
        num_attention_heads=heads, intermediate_size=4 * hidden, vision_use_head=False,
    )


def pretrained_vision(name: str):
    """The vision tower of a transformers image-text checkpoint (CLIP or SigLIP family: a dual
    encoder or its vision model alone) as ``(config, state_dict)``; sizes come from it."""
    from transformers import AutoModel

    if name == "encoder":
        raise ValueError(
            "policy 'vlm': vision_init='encoder' names the pipeline's encoder, which task=sft resolves; "
            "building the policy directly needs a checkpoint folder or hub name"
        )
    try:
        source = AutoModel.from_pretrained(name)
    except (OSError, ValueError) as e:
        raise ValueError(f"policy 'vlm': vision_init={name!r} is not a loadable transformers checkpoint: {e}") from e
    standalone = source.config.model_type in VISION_TOWERS
    tower = source if standalone else getattr(source, "vision_model", None)
    config = source.config if standalone else getattr(source.config, "vision_config", None)
    if tower is None or config is None or config.model_type not in VISION_TOWERS:
        raise ValueError(
            f"policy 'vlm': vision_init={name!r} holds a {type(source).__name__}; "
            f"valid: a checkpoint of a {' or '.join(VISION_TOWERS)} vision tower (a dual encoder or its vision model)"
        )
    return config, tower.state_dict()


def model_config(vision_config, vocab_size: int, token_ids: dict[str, int], text_hidden: int, text_layers: int,
                 text_heads: int, text_kv_heads: int):
    """The ``LlavaConfig`` of a fresh LLaVA: a Qwen2 language model of ``vocab_size`` tokens (tied
    embeddings) over ``vision_config``; ``token_ids``: its ``pad``, ``bos``, ``eos`` and ``image`` ids."""
    from transformers import LlavaConfig, Qwen2Config

    text = Qwen2Config(
        vocab_size=vocab_size, hidden_size=text_hidden, num_hidden_layers=text_layers,
        num_attention_heads=text_heads, num_key_value_heads=text_kv_heads, intermediate_size=4 * text_hidden,
        max_position_embeddings=32768, tie_word_embeddings=True, pad_token_id=token_ids["pad"],
        bos_token_id=token_ids["bos"], eos_token_id=token_ids["eos"],
    )
    grid = vision_config.image_size // vision_config.patch_size
    return LlavaConfig(
        vision_config=vision_config, text_config=text, image_token_id=token_ids["image"],
        vision_feature_select_strategy=VISION_TOWERS[vision_config.model_type], vision_feature_layer=-1,
        image_seq_length=grid * grid + (vision_config.model_type in CLS_TOWERS),
    )


def build_model(tokenizer, vision, text_hidden: int, text_layers: int, text_heads: int, text_kv_heads: int, seed: int):
    """A fresh LLaVA with a Qwen2 language model and ``vision`` (a SigLIP config, or ``(config,
    weights)`` of a pretrained tower), seeded init."""
    from transformers import LlavaForConditionalGeneration

    vision_config, vision_weights = vision if isinstance(vision, tuple) else (vision, None)
    token_ids = {"pad": tokenizer.pad_token_id, "bos": tokenizer.bos_token_id, "eos": tokenizer.eos_token_id,
                 "image": tokenizer.convert_tokens_to_ids(SPECIAL_TOKENS[0])}
    config = model_config(vision_config, len(tokenizer), token_ids, text_hidden, text_layers, text_heads, text_kv_heads)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = LlavaForConditionalGeneration(config)
    if vision_weights is not None:
        model.model.vision_tower.load_state_dict(vision_weights)
    return model


def load_pretrained(name: str, dtype: torch.dtype):
    from transformers import AutoModelForImageTextToText, AutoTokenizer

    model = AutoModelForImageTextToText.from_pretrained(name, dtype=dtype)
    tokenizer = AutoTokenizer.from_pretrained(name)
    image_id = tokenizer.convert_tokens_to_ids(SPECIAL_TOKENS[0])
    if image_id != model.config.image_token_id:
        raise ValueError(
            f"policy 'vlm': pretrained {name!r}: tokenizer id of {SPECIAL_TOKENS[0]} ({image_id}) "
            f"differs from the model's image_token_id ({model.config.image_token_id})"
        )
    return model, tokenizer


RETRAINABLE = ("packing",)
"""Options a base may be fine-tuned under whatever it was trained with: the same weights serve the
per-decision prompt and the packed stream (fine-tuning adapts them, as to any new prompt layout)."""


def check_base(pretrained: str, options: dict[str, Any]) -> None:
    """A packaged base (``base:<name>``) was trained with fixed prompt and sizes: options that
    differ from its recorded ones are an error, not silently ignored (``RETRAINABLE`` ones excepted)."""
    name = base_name(pretrained)
    if name is None:
        return
    recorded = base_key(name)["policy"]
    for option, value in options.items():
        if option in RETRAINABLE:
            continue
        if option in recorded and recorded[option] != value:
            raise ValueError(
                f"policy.{option}={value!r}: the base {pretrained!r} was trained with {option}={recorded[option]!r}; "
                f"keep its value, or train from scratch with policy.pretrained=null"
            )


def freeze_unused_vision(model) -> None:
    """Vision parameters after the selected feature layer never reach the loss: freeze them (DDP
    would otherwise wait for their gradients)."""
    cfg = model.config
    if not isinstance(cfg.vision_feature_layer, int):
        raise ValueError(f"policy 'vlm': vision_feature_layer must be one int, got {cfg.vision_feature_layer!r}")
    used = cfg.vision_feature_layer % (cfg.vision_config.num_hidden_layers + 1)
    for name, p in model.model.vision_tower.named_parameters():
        layer = re.search(r"encoder\.layers\.(\d+)\.", name)
        if "post_layernorm" in name or re.search(r"(^|\.)head\.", name) or (layer and int(layer.group(1)) >= used):
            p.requires_grad_(False)
