"""Plain-Python reference implementations of the memory definitions (lists and math, no torch)."""

from __future__ import annotations

import math
from collections.abc import Sequence

Vector = Sequence[float]


def cos(a: Vector, b: Vector) -> float:
    dot = sum(x * y for x, y in zip(a, b))
    return dot / (math.sqrt(sum(x * x for x in a)) * math.sqrt(sum(y * y for y in b)))


def amr_score(f: int, memory: list[int], emb: list[Vector], instr: Vector | None, lam: float, w_v: float, eps: float,
              times: Sequence[int] | None = None) -> float:
    """Equation 1 for candidate ``f`` against memory ``memory`` (indices into ``emb``)."""
    times = times if times is not None else range(len(emb))
    rel = 0.0 if instr is None else cos(emb[f], instr)
    if not memory:
        return lam * rel
    vis = max(cos(emb[f], emb[m]) for m in memory)
    temp = 1.0 / (min(abs(times[f] - times[m]) for m in memory) + eps)
    return lam * rel - (1 - lam) * (w_v * vis + (1 - w_v) * temp)


def greedy_amr(emb: list[Vector], instr: Vector | None, pool: list[int], k: int, lam: float, w_v: float,
               eps: float) -> list[int]:
    """K greedy argmax picks of equation 1 over ``pool`` (ties: earliest); returned in time order."""
    memory: list[int] = []
    for _ in range(min(k, len(pool))):
        best, best_score = None, -math.inf
        for f in pool:
            if f in memory:
                continue
            s = amr_score(f, memory, emb, instr, lam, w_v, eps)
            if s > best_score:
                best, best_score = f, s
        memory.append(best)
    return sorted(memory)


def streaming_amr(emb: list[Vector], instr: Vector | None, eligible: int, k: int, lam: float, w_v: float,
                  eps: float) -> list[int]:
    """Admit frames 0..eligible-1 one by one into a K-slot memory with the swap rule."""
    memory: list[int] = []
    for c in range(eligible):
        if len(memory) < k:
            memory.append(c)
            continue
        best_slot, best_gain = None, 0.0
        for slot, m in enumerate(memory):
            rest = memory[:slot] + memory[slot + 1:]
            gain = amr_score(c, rest, emb, instr, lam, w_v, eps) - amr_score(m, rest, emb, instr, lam, w_v, eps)
            if gain > best_gain:
                best_slot, best_gain = slot, gain
        if best_slot is not None:
            memory[best_slot] = c
    return sorted(memory)


def uniform(n: int, k: int) -> list[int]:
    if k >= n:
        return list(range(n))
    if k == 1:
        return [n - 1]
    return [math.floor(i * (n - 1) / (k - 1) + 0.5) for i in range(k)]


def voxel_mask(depths, poses, indices: list[int], grid: int, hfov: float, cam_h: float, voxel: float,
               max_depth: float) -> list[list[bool]]:
    """Per sampled frame and patch: keep unless a newer sampled frame has a token in the same voxel."""
    owner: dict[tuple[int, int, int], int] = {}
    cells: list[list[tuple[int, int, int] | None]] = []
    for row_i, t in enumerate(indices):
        d = depths[t]
        h, w = len(d), len(d[0])
        f = (w / 2) / math.tan(math.radians(hfov) / 2)
        x, y, th = poses[t]
        frame_cells = []
        for pr in range(grid):
            for pc in range(grid):
                r, c = int((pr + 0.5) * h / grid), int((pc + 0.5) * w / grid)
                z = d[r][c]
                if not (math.isfinite(z) and 0 < z <= max_depth):
                    frame_cells.append(None)
                    continue
                right = (c + 0.5 - w / 2) / f * z
                up = (h / 2 - (r + 0.5)) / f * z
                p = (x + math.cos(th) * z + math.sin(th) * right, y + math.sin(th) * z - math.cos(th) * right, cam_h + up)
                cell = tuple(math.floor(v / voxel) for v in p)
                frame_cells.append(cell)
                owner[cell] = row_i  # later (newer) frames overwrite
        cells.append(frame_cells)
    return [[cell is None or owner[cell] == i for cell in fc] for i, fc in enumerate(cells)]
