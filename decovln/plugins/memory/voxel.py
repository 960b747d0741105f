"""``voxel``: StreamVLN's slow memory with voxel-based spatial pruning (RGB-D).

StreamVLN samples its slow memory uniformly over the history and prunes the tokens of those frames
that fall into the same 3-D voxel, keeping only the newest. StreamVLN did not release that part; this
is it from its description: every frame's ``patch_grid x patch_grid`` patch tokens are back-projected
with the depth at the patch centre, the pinhole intrinsics of ``hfov`` and the pose (x, y, heading;
camera at ``camera_height``) into world points, quantised to ``voxel_size`` voxels when the frame
arrives; ``select`` samples K frames uniformly and keeps, per voxel, only the token of the newest
sampled frame. Tokens without valid depth (0, negative, non-finite or beyond ``max_depth``) are kept.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.types import FrameRecord, MemorySelection
from decovln.plugins.memory.bank import FrameClock, check_positive_int
from decovln.plugins.memory.uniform import uniform_indices

INVALID = torch.iinfo(torch.int64).min


def patch_centre_pixels(height: int, width: int, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column pixel indices of the ``grid x grid`` patch centres (row-major token order)."""
    rows = ((np.arange(grid) + 0.5) * height / grid).astype(np.int64)
    cols = ((np.arange(grid) + 0.5) * width / grid).astype(np.int64)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return rr.reshape(-1), cc.reshape(-1)


def backproject_patches(
    depth: np.ndarray, pose: tuple[float, float, float], grid: int, hfov_deg: float, camera_height: float
) -> np.ndarray:
    """World points ``[grid*grid, 3]`` (x, y, z up) of the patch centres; NaN where depth is invalid.

    ``depth`` is z-depth along the optical axis (``[H, W]`` or ``[H, W, 1]``, metres).
    """
    d = np.asarray(depth, dtype=np.float64).reshape(depth.shape[0], depth.shape[1])
    h, w = d.shape
    rows, cols = patch_centre_pixels(h, w, grid)
    z = d[rows, cols]
    f = (w / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    right = (cols + 0.5 - w / 2.0) / f * z
    up = (h / 2.0 - (rows + 0.5)) / f * z
    x, y, heading = (float(v) for v in pose)
    c, s = math.cos(heading), math.sin(heading)
    points = np.stack([x + c * z + s * right, y + s * z - c * right, camera_height + up], axis=1)
    points[~(np.isfinite(z) & (z > 0))] = np.nan
    return points


@MEMORY.register("voxel")
class VoxelMemory(MemoryStrategy):
    """Uniform K frames, tokens pruned to the newest per ``voxel_size`` voxel; ``token_mask`` ``[K, grid²]``."""

    requires_depth = True

    def __init__(
        self,
        k: int = 8,
        voxel_size: float = 0.5,
        patch_grid: int = 8,
        hfov: float = 90.0,
        camera_height: float = 1.25,
        max_depth: float = 10.0,
        recent_window: int = 4,
    ) -> None:
        self.k = check_positive_int("voxel", "k", k)
        self.patch_grid = check_positive_int("voxel", "patch_grid", patch_grid)
        for option, value in (("voxel_size", voxel_size), ("max_depth", max_depth)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ValueError(f"memory 'voxel': option '{option}' must be a positive number, got {value!r}")
        if isinstance(hfov, bool) or not isinstance(hfov, (int, float)) or not 0 < hfov < 180:
            raise ValueError(f"memory 'voxel': option 'hfov' must be in (0, 180) degrees, got {hfov!r}")
        self.voxel_size, self.hfov, self.max_depth = float(voxel_size), float(hfov), float(max_depth)
        self.camera_height = float(camera_height)
        self.clock = FrameClock("voxel", recent_window)
        self.recent_window = self.clock.recent_window
        self.reset(None)

    def reset(self, instruction_embedding: torch.Tensor | None) -> None:
        self.clock.reset()
        self.keys = torch.empty(0, self.patch_grid**2, dtype=torch.int64)

    def voxel_keys(self, record: FrameRecord) -> torch.Tensor:
        """One int64 voxel id per patch token (``INVALID`` where depth is invalid)."""
        if record.depth is None:
            raise ValueError(f"memory 'voxel' needs depth (RGB-D): FrameRecord.depth of t={record.t} is None")
        points = backproject_patches(record.depth, record.pose, self.patch_grid, self.hfov, self.camera_height)
        depth_ok = np.isfinite(points[:, 0])
        rows, cols = patch_centre_pixels(record.depth.shape[0], record.depth.shape[1], self.patch_grid)
        depth_ok &= np.asarray(record.depth).reshape(record.depth.shape[:2])[rows, cols] <= self.max_depth
        cells = np.floor(np.where(depth_ok[:, None], points, 0.0) / self.voxel_size).astype(np.int64)
        cells = np.clip(cells, -(2**20), 2**20 - 1) + 2**20  # 21 bits per axis
        keys = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
        keys[~depth_ok] = INVALID
        return torch.from_numpy(keys)

    def observe(self, record: FrameRecord) -> None:
        keys = self.voxel_keys(record)
        self.clock.tick(record)
        n = self.clock.count - 1
        if n == len(self.keys):  # grow the per-frame key table by doubling
            grown = torch.empty(max(16, 2 * n), keys.numel(), dtype=torch.int64)
            grown[:n] = self.keys[:n]
            self.keys = grown
        self.keys[n] = keys

    def select(self) -> MemorySelection:
        indices = uniform_indices(self.clock.eligible, self.k)
        if not indices:
            return MemorySelection([], np.zeros((0, self.patch_grid**2), dtype=bool))
        keys = self.keys[indices]  # [K, P], time order
        rows = torch.arange(len(indices)).repeat_interleave(keys.shape[1])
        voxels, inverse = torch.unique(keys.reshape(-1), return_inverse=True)
        newest = torch.full((len(voxels),), -1, dtype=torch.long)
        newest.scatter_reduce_(0, inverse, rows, reduce="amax")
        mask = ((newest[inverse] == rows) | (keys.reshape(-1) == INVALID)).reshape(keys.shape)
        return MemorySelection(indices, mask.numpy())

    @property
    def nbytes(self) -> int:
        return self.clock.count * self.patch_grid**2 * 8
