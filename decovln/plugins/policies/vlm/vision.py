"""Frames to visual tokens: preprocessing, the LLaVA feature path, pooling and token masks.

A frame gives ``prefix + grid**2`` projected tokens: ``prefix`` global tokens (CLIP's CLS token,
which carries what the contrastive loss trained), then the row-major patch grid. Memory frames may
be pooled (bilinear, as LLaVA-Video's 2-D pooling) to ``prefix + ceil(grid / pool)**2`` tokens; a
memory token mask (any square size) is resized onto the patch grid (global tokens are always kept)
and masked tokens are dropped from the sequence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F


def preprocess(frames: torch.Tensor, size: int, mean: Sequence[float], std: Sequence[float]) -> torch.Tensor:
    """uint8 ``[N, H, W, 3]`` -> normalised float ``[N, 3, size, size]`` on the frames' device."""
    x = frames.permute(0, 3, 1, 2).float() / 255.0
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
    mean_t = torch.tensor(mean, device=x.device).view(1, 3, 1, 1)
    std_t = torch.tensor(std, device=x.device).view(1, 3, 1, 1)
    return (x - mean_t) / std_t


def vision_features(model, pixels: torch.Tensor) -> torch.Tensor:
    """LLaVA's vision features ``[N, tokens, vision hidden]`` (the selected tower layer and select
    strategy), the projector's input."""
    cfg = model.config
    hidden = model.model.vision_tower(pixels, output_hidden_states=True).hidden_states[cfg.vision_feature_layer]
    if cfg.vision_feature_select_strategy == "default":
        hidden = hidden[:, 1:]
    return hidden


def pooled_grid(grid: int, pool: int) -> int:
    return math.ceil(grid / pool)


def pool_tokens(tokens: torch.Tensor, pool: int, prefix: int = 0) -> torch.Tensor:
    """``[N, prefix + grid**2, D]`` -> ``[N, prefix + ceil(grid/pool)**2, D]`` by bilinear resizing
    of the patch grid (the ``prefix`` global tokens pass unchanged)."""
    if pool == 1:
        return tokens
    if prefix:
        return torch.cat([tokens[:, :prefix], pool_tokens(tokens[:, prefix:], pool)], dim=1)
    n, count, dim = tokens.shape
    grid = math.isqrt(count)
    side = pooled_grid(grid, pool)
    x = tokens.transpose(1, 2).reshape(n, dim, grid, grid).float()
    x = F.interpolate(x, size=(side, side), mode="bilinear", align_corners=False).to(tokens.dtype)
    return x.reshape(n, dim, side * side).transpose(1, 2)


def resize_mask(mask: np.ndarray | torch.Tensor | None, side: int, prefix: int = 0) -> torch.Tensor:
    """A patch keep-mask of any square length -> bool ``[prefix + side**2]`` (a cell is kept if any
    of its source tokens is kept; the ``prefix`` global tokens always are); ``None`` keeps every token."""
    if prefix:
        return torch.cat([torch.ones(prefix, dtype=torch.bool), resize_mask(mask, side)])
    if mask is None:
        return torch.ones(side * side, dtype=torch.bool)
    m = torch.as_tensor(np.asarray(mask)).bool().flatten()
    src = math.isqrt(m.numel())
    if src * src != m.numel():
        raise ValueError(f"policy 'vlm': a memory token mask row has {m.numel()} entries; it must be a square grid")
    if src == side:
        return m
    grid = m.float().view(1, 1, src, src)
    if src > side:
        out = F.adaptive_max_pool2d(grid, side)
    else:
        out = F.interpolate(grid, size=(side, side), mode="nearest")
    return out.flatten() > 0
