"""``amr``: Adaptive Memory Refinement, the paper's greedy selection (equation 1).

K times, pick from the pool C minus the memory M

    f* = argmax  λ_R·cos(e_f, e_I) − (1 − λ_R)·(w_V·max_m cos(e_f, e_m) + w_T / (min_m |t_f − t_m| + ε))

with ``w_T = 1 − w_V`` and a zero penalty while M is empty. The pool is every eligible past frame, or
the ``pool_size`` most recent ones. Frame embeddings and their relevance are cached as frames
arrive, and the greedy loop updates the per-candidate max-similarity / min-time-gap vectors after
each pick, so one decision costs O(K · pool · d).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch

from decovln.core.interfaces import MEMORY, MemoryStrategy, check_replay_steps
from decovln.core.types import FrameRecord, MemorySelection
from decovln.plugins.memory.bank import (
    EmbeddingBank,
    FrameClock,
    as_unit_vector,
    check_positive_int,
    check_unit_interval,
)


REPLAY_BLOCK = 256
"""Steps ``replay`` selects at once (its work arrays are ``REPLAY_BLOCK`` x the pool)."""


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


def greedy_amr_prefixes(
    emb: torch.Tensor, rel: torch.Tensor, pools: list[int], k: int, lambda_r: float, w_v: float, eps: float
) -> list[list[int]]:
    """``greedy_amr`` over the prefix pools ``[0, P)`` of one bank, for every ``P > 0`` of ``pools`` at
    once: entry ``s`` is ``greedy_amr(emb[:P_s], rel[:P_s], arange(P_s), ...)``, float for float (the
    elementwise terms are batched over the pools; each pick's similarities are the same
    matrix-vector product ``emb[:P_s] @ emb[j]``)."""
    rows, width = len(pools), max(pools)
    w_t = 1.0 - w_v
    score = lambda_r * rel[:width]
    times = torch.arange(width, dtype=torch.float32)
    blocked = torch.arange(width)[None, :] >= torch.tensor(pools)[:, None]  # outside the pool, or taken
    max_sim = torch.full((rows, width), -torch.inf)
    min_dt = torch.full((rows, width), torch.inf)
    row_sims = [(max_sim[s, :pool], emb[:pool]) for s, pool in enumerate(pools)]  # views, updated in place
    frames = emb.unbind(0)
    picks: list[list[int]] = [[] for _ in pools]
    for i in range(min(k, width)):
        if i == 0:
            objective = score.expand(rows, width).clone()
        else:
            objective = score - (1.0 - lambda_r) * (w_v * max_sim + w_t / (min_dt + eps))
        objective[blocked] = -torch.inf
        best = torch.argmax(objective, dim=1)
        active = torch.tensor([s for s, pool in enumerate(pools) if pool > i])
        picked = best[active]
        for s, j in zip(active.tolist(), picked.tolist()):
            picks[s].append(j)
            sims, pool_emb = row_sims[s]
            torch.maximum(sims, torch.mv(pool_emb, frames[j]), out=sims)
        min_dt[active] = torch.minimum(min_dt[active], (times[None, :] - times[picked, None]).abs())
        blocked[active, picked] = True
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

    def replay(self, frames: Sequence[FrameRecord], steps: Iterable[int]) -> dict[int, MemorySelection]:
        """Every step's selection from one pass over the frames (``greedy_amr_prefixes``); with a
        ``pool_size`` the bank drops old frames, so step by step."""
        wanted = sorted(set(steps))
        if self.pool_size is not None or not wanted:
            return super().replay(frames, wanted)
        check_replay_steps(wanted, frames)
        for record in frames[: wanted[-1] + 1]:
            self.observe(record)
        pools = [max(0, t + 1 - self.recent_window) for t in wanted]
        out = {t: MemorySelection([]) for t, pool in zip(wanted, pools) if pool == 0}
        chosen = [(t, pool) for t, pool in zip(wanted, pools) if pool > 0]
        for block in range(0, len(chosen), REPLAY_BLOCK):  # [steps, pool] work arrays, bounded
            part = chosen[block: block + REPLAY_BLOCK]
            emb, rel = self.bank.rows(0, part[-1][1])
            picks = greedy_amr_prefixes(emb, rel, [pool for _, pool in part], self.k, self.lambda_r, self.w_v, self.eps)
            out.update({t: MemorySelection(sorted(p)) for (t, _), p in zip(part, picks)})
        return out

    def live_frames(self) -> range:
        return range(self.pool_range()[0], self.clock.count)

    @property
    def nbytes(self) -> int:
        return self.bank.nbytes
