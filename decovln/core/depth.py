"""The dense depth target: per-cell log depth of a ViT's patch grid (an encoder's depth supervision,
a policy's depth read-out and the encoder's depth probe)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def cell_log_depth(depth: np.ndarray | torch.Tensor, grid: int, cells: int) -> torch.Tensor:
    """log1p of the mean depth of every ``cells x cells`` cell of every patch of a ``grid x grid`` patch
    grid: ``depth`` ``[N, H, W, 1]`` metres → ``[N, grid*grid, cells*cells]``, patches row-major and
    cells row-major within a patch (the order of a ViT's patch tokens)."""
    depth = torch.as_tensor(depth, dtype=torch.float32)
    if depth.ndim != 4 or depth.shape[-1] != 1:
        raise ValueError(f"depth must be [N, H, W, 1], got {list(depth.shape)}")
    side = grid * cells
    mean = F.interpolate(depth.permute(0, 3, 1, 2), size=(side, side), mode="area")  # [N, 1, side, side]
    mean = mean.reshape(-1, grid, cells, grid, cells).permute(0, 1, 3, 2, 4)
    return torch.log1p(mean.reshape(-1, grid * grid, cells * cells))
