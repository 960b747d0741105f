"""The ``vlm`` policy's model for the memory plan: built on the meta device from its options alone.

The transformers config comes from the options (a fresh model's sizes), from a local checkpoint
folder or packaged base (its ``config.json``), from the architectures written out in
``vlm/architectures.py`` (the paper's 7B checkpoint), or from the local Hugging Face cache; never
from a download. A fresh model's vocabulary is planned at ``tokenizer_vocab_size`` plus the added
action tokens, the size its trained tokenizer reaches at most.

Text tokens are estimated: the instruction at its ``max_instruction_tokens`` cap and the fixed prompt
texts at ``CHARS_PER_TOKEN`` characters a token (English under a byte-level BPE such as Qwen2's;
special tokens count one each). Activation values per token and layer are those a layer keeps for
its backward pass: a Qwen2 decoder layer (RMS norms, rotary q/k, SDPA, SwiGLU) ``8h + 3kv + 4i``, a
SigLIP/CLIP encoder layer (layer norms, SDPA, GELU MLP) ``9h + 2i`` (``h`` hidden, ``kv`` key-value
width, ``i`` intermediate).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

import decovln.plugins.policies.vlm.model as vlm_model
from decovln.core.actions import CHUNK_SIZE, Action
from decovln.core.bases import resolve_pretrained
from decovln.core.interfaces import RECENT_FRAMES
from decovln.core.model_shape import ModelShape, Stack
from decovln.plugins.policies.vlm.architectures import EMBEDDED
from decovln.plugins.policies.vlm.prompt import SPECIAL_TOKENS, action_tokens, answer_text, prompt_pieces

CHARS_PER_TOKEN = 4
DTYPE_BYTES = {"float32": 4, "bfloat16": 2, "float16": 2}
NO_CONFIG = ("policy 'vlm': pretrained={name!r} has no config here without a download: valid are a checkpoint folder, "
             "base:<name>, a checkpoint in the local Hugging Face cache, or one written out in vlm/architectures.py ({known})")


def text_tokens(text: str) -> int:
    for special in SPECIAL_TOKENS:
        text = text.replace(special, "\0")
    return math.ceil(len(text) / CHARS_PER_TOKEN)


def hub_config(name: str):
    """The transformers config of a checkpoint named ``pretrained``, found without a download."""
    from transformers import AutoConfig

    if name in EMBEDDED:
        return EMBEDDED[name]()
    local = resolve_pretrained(name)
    try:
        return AutoConfig.from_pretrained(local, local_files_only=not Path(local).is_dir())
    except (OSError, ValueError):
        raise ValueError(NO_CONFIG.format(name=name, known=", ".join(EMBEDDED))) from None


def config_of(options: dict[str, Any]):
    """The transformers config the options build (see the module docstring)."""
    if options.get("pretrained") is not None:
        return hub_config(str(options["pretrained"]))
    init = options.get("vision_init")
    if init not in (None, "encoder"):  # a pretrained tower's own sizes
        vision = hub_config(str(init))
        vision = getattr(vision, "vision_config", vision)
    else:  # vision_init=encoder: the encoder's tower (task=sft resolves it), planned at the policy's sizes
        vision = vlm_model.vision_config(options.get("image_size", 64), options.get("patch_size", 8),
                                         options.get("vision_hidden", 128), options.get("vision_layers", 2),
                                         options.get("vision_heads", 4))
    vocabulary = options.get("vocabulary", "words")
    vocab = int(options.get("tokenizer_vocab_size", 1000)) + len(action_tokens(vocabulary))
    ids = {"pad": 0, "bos": 2, "eos": 3, "image": 4}
    return vlm_model.model_config(vision, vocab, ids, options.get("text_hidden", 256), options.get("text_layers", 4),
                                  options.get("text_heads", 4), options.get("text_kv_heads", 2))


def unique_count(module: torch.nn.Module, seen: set[int]) -> int:
    """Parameters of ``module`` not yet in ``seen`` (tied weights count once), added to it."""
    count = 0
    for p in module.parameters():
        if id(p) not in seen:
            seen.add(id(p))
            count += p.numel()
    return count


def sample_tokens(options: dict[str, Any], full: int, pooled: int, memory_frames: int, steps: int) -> tuple[int, int, int, str]:
    """``(language-model tokens, frames through the tower, labelled positions, description)`` of one
    training sample: a per-decision prompt, or a stream-packed episode of ``steps`` steps."""
    vocabulary = options.get("vocabulary", "words")
    pieces = prompt_pieces(vocabulary, options.get("instruction_position", "before"))
    instruction = int(options.get("max_instruction_tokens", 512))
    longest = max((answer_text([a] * CHUNK_SIZE, vocabulary) for a in Action if a != Action.STOP), key=len)
    answer = text_tokens(longest) + 1  # and the end token
    action = max(text_tokens(answer_text([a], vocabulary)) for a in Action)
    head = text_tokens(pieces["head"] + pieces["task"]) + instruction
    labelled = instruction if options.get("instruction_loss") else 0
    if options.get("packing"):
        per_step = full + (pooled if pooled != full else 0) + action + 1 + answer
        tokens = head + steps * per_step
        return tokens, steps, labelled + steps * answer, (
            f"stream-packed episode of {steps} steps (plan.episode_steps): {head} text tokens, then per step a frame "
            f"({full}{f' + {pooled} pooled' if pooled != full else ''} tokens), an action and an answer ({action + 1 + answer})")
    frames = memory_frames + RECENT_FRAMES
    history = int(options.get("history", 0))
    text = (head + text_tokens(pieces["memory"] + pieces["current"] + pieces["tail"]) + frames * text_tokens(pieces["newline"])
            + (text_tokens(pieces["history"]) + history * action if history else 0) + answer)
    visual = memory_frames * pooled + RECENT_FRAMES * full
    return text + visual, frames, labelled + answer, (
        f"per-decision prompt: {memory_frames} memory frames x {pooled} + {RECENT_FRAMES} recent x {full} visual tokens "
        f"+ ~{text} text tokens (the instruction at max_instruction_tokens={instruction})")


def model_shape(options: dict[str, Any], memory_frames: int, episode_steps: int) -> ModelShape:
    """The ``ModelShape`` of the model ``options`` build, on the meta device."""
    from transformers import AutoModelForImageTextToText
    from transformers.modeling_layers import GradientCheckpointingLayer

    config = config_of(options)
    with torch.device("meta"):
        model = AutoModelForImageTextToText.from_config(config)
    vlm_model.freeze_unused_vision(model)
    seen: set[int] = set()
    parts = {"vision tower": unique_count(model.model.vision_tower, seen),
             "projector": unique_count(model.model.multi_modal_projector, seen),
             "language model": unique_count(model.model.language_model, seen),
             "lm head": unique_count(model.lm_head, seen)}
    parts["other"] = unique_count(model, seen)
    frozen = sum(p.numel() for p in {id(p): p for p in model.parameters() if not p.requires_grad}.values())
    units = [sum(p.numel() for p in m.parameters()) for m in model.modules() if isinstance(m, GradientCheckpointingLayer)]
    vision, text = config.vision_config, config.text_config
    grid = vision.image_size // vision.patch_size
    prefix = int(config.vision_feature_select_strategy == "full" and vision.model_type in vlm_model.CLS_TOWERS)
    pool = int(options.get("pool", 1))
    full = prefix + grid * grid
    pooled = prefix + math.ceil(grid / pool) ** 2 if pool > 1 else full
    tokens, frames, labelled, sample = sample_tokens(options, full, pooled, memory_frames, episode_steps)
    head_dim = getattr(text, "head_dim", None) or text.hidden_size // text.num_attention_heads
    kv = text.num_key_value_heads * head_dim
    tower = grid * grid + int(vision.model_type in vlm_model.CLS_TOWERS)
    stacks = (
        Stack("vision tower", vision.num_hidden_layers, frames * tower, vision.hidden_size,
              9 * vision.hidden_size + 2 * vision.intermediate_size, vision=True),
        Stack("language model", text.num_hidden_layers, tokens, text.hidden_size,
              8 * text.hidden_size + 3 * kv + 4 * text.intermediate_size),
    )
    return ModelShape(parts={k: v for k, v in parts.items() if v}, vision=parts["vision tower"], frozen=frozen,
                      largest_unit=max(units, default=0), root=sum(parts.values()) - sum(units),
                      weight_bytes=DTYPE_BYTES[options.get("dtype", "float32")], stacks=stacks,
                      logits=labelled * text.vocab_size, sample_tokens=tokens, sample=sample,
                      packed=bool(options.get("packing")))
