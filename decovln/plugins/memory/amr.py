"""``amr``: Adaptive Memory Refinement, the paper's greedy selection (equation 1).

K times, pick from the pool C minus the memory M

    f* = argmax  λ_R·cos(e_f, e_I) − (1 − λ_R)·(w_V·max_m cos(e_f, e_m) + w_T / (min_m |t_f − t_m| + ε))

with ``w_T = 1 − w_V`` and a zero penalty while M is empty. The pool is every eligible past frame, or
the ``pool_size`` most recent ones. Frame embeddings and their relevance are cached as frames
arrive, and the greedy loop updates the per-candidate max-similarity / min-time-gap vectors after
each pick, so one decision costs O(K · pool · d).
"""

from __future__ import annotations

import torch

from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.types import FrameRecord, MemorySelection
from decovln.plugins.memory.bank import (
    EmbeddingBank,
    FrameClock,
    as_unit_vector,
    check_positive_int,
    check_unit_interval,
)


def check_amr_options(strategy: str, k: int, lambda_r: float, w_v: float, eps: float) -> tuple[int, float, float, float]:
    k = check_positive_int(strategy, "k", k)
    lambda_r = check_unit_interval(strategy, "lambda_r", lambda_r)
    w_v = check_unit_interval(strategy, "w_v", w_v)
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not eps > 0:
        raise ValueError(f"memory {strategy!r}: option 'eps' must be a positive number, got {eps!r}")
    return k, lambda_r, w_v, float(eps)


def greedy_amr(
    emb: torch.Tensor, rel: torch.Tensor, times: torch.Tensor, k: int, lambda_r: float, w_v: float, eps: float
) -> torch.Tensor:
    """Greedy equation-1 selection over a pool; returns pool positions in pick order.

    ``emb`` ``[P, d]`` unit-norm, ``rel`` ``[P]`` = cos(e_f, e_I), ``times`` ``[P]`` float timestamps.
    Ties go to the earliest frame.
    """
    pool = emb.shape[0]
    k = min(k, pool)
    w_t = 1.0 - w_v
    score = lambda_r * rel
    max_sim = torch.full((pool,), -torch.inf)
    min_dt = torch.full((pool,), torch.inf)
    taken = torch.zeros(pool, dtype=torch.bool)
    picks = torch.empty(k, dtype=torch.long)
    for i in range(k):
        if i == 0:
            objective = score.clone()
        else:
            objective = score - (1.0 - lambda_r) * (w_v * max_sim + w_t / (min_dt + eps))
        objective[taken] = -torch.inf
        j = int(torch.argmax(objective))
        picks[i] = j
        taken[j] = True
        max_sim = torch.maximum(max_sim, emb @ emb[j])
        min_dt = torch.minimum(min_dt, (times - times[j]).abs())
    return picks


@MEMORY.register("amr")
class AMRMemory(MemoryStrategy):
    """Equation-1 greedy memory over all eligible past frames (or the ``pool_size`` most recent)."""

    def __init__(
        self,
        k: int = 8,
        lambda_r: float = 0.5,
        w_v: float = 0.5,
        eps: float = 1e-6,
        pool_size: int | None = None,
        recent_window: int = 4,
    ) -> None:
        self.k, self.lambda_r, self.w_v, self.eps = check_amr_options("amr", k, lambda_r, w_v, eps)
        self.pool_size = None if pool_size is None else check_positive_int("amr", "pool_size", pool_size)
        self.clock = FrameClock("amr", recent_window)
        self.recent_window = self.clock.recent_window
        keep = None if self.pool_size is None else self.pool_size + self.clock.recent_window
        self.bank = EmbeddingBank("amr", keep_last=keep)
        self.needs_all_frames = self.pool_size is None  # a pool bounds what select can return

    def reset(self, instruction_embedding: torch.Tensor | None) -> None:
        self.clock.reset()
        instr = None if instruction_embedding is None else as_unit_vector(instruction_embedding, "instruction embedding")
        self.bank.clear(instr)

    def observe(self, record: FrameRecord) -> None:
        self.clock.tick(record)
        self.bank.append(record)

    def pool_range(self) -> tuple[int, int]:
        """``[t_from, t_to)`` of the candidate pool at the current step."""
        t_to = self.clock.eligible
        t_from = 0 if self.pool_size is None else max(0, t_to - self.pool_size)
        return t_from, t_to

    def select(self) -> MemorySelection:
        t_from, t_to = self.pool_range()
        if t_to <= t_from:
            return MemorySelection([])
        emb, rel = self.bank.rows(t_from, t_to)
        times = torch.arange(t_from, t_to, dtype=torch.float32)
        picks = greedy_amr(emb, rel, times, self.k, self.lambda_r, self.w_v, self.eps)
        return MemorySelection(sorted(t_from + int(p) for p in picks))

    def live_frames(self) -> range:
        return range(self.pool_range()[0], self.clock.count)

    @property
    def nbytes(self) -> int:
        return self.bank.nbytes
