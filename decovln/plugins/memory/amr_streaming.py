"""``amr_streaming``: the paper's "pre-hoc" filtering — AMR with storage bounded by K.

Each frame, once it leaves the recent window, is admitted or rejected against the K-frame memory M
with the objective of equation 1. While M has free slots the frame is admitted. Otherwise, for
every member m, the frame's equation-1 score against M \\ {m} is compared with m's own score
against M \\ {m}; if the best difference is positive the frame replaces that member (the swap that
raises the objective most), else it is dropped. Pairwise similarities and time gaps of the members
are cached, so an admission costs O(K · d) (O(K²) more when a swap happens) and storage never
grows with the episode length.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch

from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.types import FrameRecord, MemorySelection
from decovln.plugins.memory.amr import check_amr_options
from decovln.plugins.memory.bank import FrameClock


def _leave_one_out(values: np.ndarray, largest: bool) -> np.ndarray:
    """For a vector ``v`` ``[n]`` (n >= 2): max (or min) over ``v`` without entry ``i``, for every ``i``."""
    best = int(np.argmax(values) if largest else np.argmin(values))
    rest = values.copy()
    rest[best] = -np.inf if largest else np.inf
    out = np.full_like(values, values[best])
    out[best] = rest.max() if largest else rest.min()
    return out


def _unit(value: np.ndarray | torch.Tensor, what: str) -> np.ndarray:
    vec = (value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)).astype(np.float32).reshape(-1)
    norm = float(np.sqrt(vec @ vec))
    if not np.isfinite(norm) or norm == 0:
        raise ValueError(f"{what} must be a finite non-zero vector")
    return vec / norm


@MEMORY.register("amr_streaming")
class StreamingAMRMemory(MemoryStrategy):
    """Bounded AMR: K slots, each frame admitted or swapped in O(K) when it leaves the recent window.

    Plain numpy on K-sized arrays: per-frame work is a few tiny vector operations. Only members and
    frames still in the recent window can be selected, so the loop holds K + window frames.
    """

    needs_all_frames = False

    def __init__(
        self,
        k: int = 8,
        lambda_r: float = 0.5,
        w_v: float = 0.5,
        eps: float = 1e-6,
        recent_window: int = 4,
    ) -> None:
        self.k, self.lambda_r, self.w_v, self.eps = check_amr_options("amr_streaming", k, lambda_r, w_v, eps)
        self.w_t = 1.0 - self.w_v
        self.clock = FrameClock("amr_streaming", recent_window)
        self.recent_window = self.clock.recent_window
        self.reset(None)

    def reset(self, instruction_embedding: torch.Tensor | None) -> None:
        self.clock.reset()
        self.instruction = None if instruction_embedding is None else _unit(instruction_embedding, "instruction embedding")
        self.pending: deque[tuple[int, np.ndarray]] = deque()
        self.size = 0
        self.emb = np.empty((0, 0), np.float32)
        self.rel = np.empty(self.k)
        self.times = np.empty(self.k)
        self.sim = np.zeros((self.k, self.k))  # member-member cosine
        self.gap = np.zeros((self.k, self.k))  # member-member |t_a - t_b|
        self.own = np.empty(self.k)  # each member's equation-1 score against the other members

    def observe(self, record: FrameRecord) -> None:
        self.clock.tick(record)
        if record.embedding is None:
            raise ValueError(
                f"memory 'amr_streaming' needs frame embeddings: FrameRecord.embedding of t={record.t} is None "
                f"(encode frames with the encoder before observe)"
            )
        self.pending.append((record.t, _unit(record.embedding, f"FrameRecord.embedding of t={record.t}")))
        while self.pending and self.pending[0][0] < self.clock.eligible:
            self._admit(*self.pending.popleft())

    def _penalty(self, max_sim: np.ndarray, min_gap: np.ndarray) -> np.ndarray:
        return (1.0 - self.lambda_r) * (self.w_v * max_sim + self.w_t / (min_gap + self.eps))

    def _admit(self, t: int, vec: np.ndarray) -> None:
        if self.emb.size == 0:
            self.emb = np.empty((self.k, vec.size), np.float32)
            if self.instruction is not None and self.instruction.size != vec.size:
                raise ValueError(
                    f"memory 'amr_streaming': instruction embedding has dim {self.instruction.size} "
                    f"but frame embeddings have dim {vec.size}"
                )
        rel = 0.0 if self.instruction is None else float(vec @ self.instruction)
        n = self.size
        sims = (self.emb[:n] @ vec).astype(np.float64)
        gaps = np.abs(self.times[:n] - t)
        if n < self.k:
            self._place(n, t, vec, rel, sims, gaps)
            self.size += 1
            self._refresh_own()
            return
        if n == 1:
            candidate = np.full(1, self.lambda_r * rel)
        else:
            candidate = self.lambda_r * rel - self._penalty(
                _leave_one_out(sims, largest=True), _leave_one_out(gaps, largest=False)
            )
        gain = candidate - self.own
        slot = int(np.argmax(gain))
        if gain[slot] > 0:
            sims[slot], gaps[slot] = 1.0, 0.0
            self._place(slot, t, vec, rel, sims, gaps)
            self._refresh_own()

    def _place(self, slot: int, t: int, vec: np.ndarray, rel: float, sims: np.ndarray, gaps: np.ndarray) -> None:
        n = len(sims)
        self.emb[slot], self.rel[slot], self.times[slot] = vec, rel, float(t)
        self.sim[slot, :n], self.sim[:n, slot] = sims, sims
        self.gap[slot, :n], self.gap[:n, slot] = gaps, gaps
        self.sim[slot, slot], self.gap[slot, slot] = 1.0, 0.0

    def _refresh_own(self) -> None:
        n = self.size
        if n == 1:
            self.own[0] = self.lambda_r * self.rel[0]
            return
        eye = np.eye(n, dtype=bool)
        max_sim = np.where(eye, -np.inf, self.sim[:n, :n]).max(axis=1)
        min_gap = np.where(eye, np.inf, self.gap[:n, :n]).min(axis=1)
        self.own[:n] = self.lambda_r * self.rel[:n] - self._penalty(max_sim, min_gap)

    def select(self) -> MemorySelection:
        return MemorySelection(sorted(int(t) for t in self.times[: self.size]))

    def live_frames(self) -> list[int]:
        return [int(t) for t in self.times[: self.size]] + [t for t, _ in self.pending]

    @property
    def nbytes(self) -> int:
        arrays = [self.emb, self.rel, self.times, self.sim, self.gap, self.own, *(v for _, v in self.pending)]
        return sum(x.nbytes for x in arrays)
