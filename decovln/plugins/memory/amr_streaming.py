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

import torch

from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.types import FrameRecord, MemorySelection
from decovln.plugins.memory.amr import check_amr_options
from decovln.plugins.memory.history import FrameClock, as_unit_vector


def _leave_one_out(values: torch.Tensor, largest: bool) -> torch.Tensor:
    """For a vector ``v`` ``[n]`` (n >= 2): max (or min) over ``v`` without entry ``i``, for every ``i``."""
    top = torch.topk(values, 2, largest=largest)
    out = torch.full_like(values, float(top.values[0]))
    out[top.indices[0]] = top.values[1]
    return out


@MEMORY.register("amr_streaming")
class StreamingAMRMemory(MemoryStrategy):
    """Bounded AMR: K slots, each frame admitted or swapped in O(K) when it leaves the recent window."""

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
        self.reset(None)

    def reset(self, instruction_embedding: torch.Tensor | None) -> None:
        self.clock.reset()
        self.instruction = (
            None if instruction_embedding is None else as_unit_vector(instruction_embedding, "instruction embedding")
        )
        self.pending: deque[tuple[int, torch.Tensor]] = deque()
        self.size = 0
        self.emb = torch.empty(0)
        self.rel = torch.empty(self.k)
        self.times = torch.empty(self.k)
        self.sim = torch.zeros(self.k, self.k)  # member-member cosine
        self.gap = torch.zeros(self.k, self.k)  # member-member |t_a - t_b|
        self.own = torch.empty(self.k)  # each member's equation-1 score against the other members

    def observe(self, record: FrameRecord) -> None:
        self.clock.tick(record)
        if record.embedding is None:
            raise ValueError(
                f"memory 'amr_streaming' needs frame embeddings: FrameRecord.embedding of t={record.t} is None "
                f"(encode frames with the encoder before observe)"
            )
        self.pending.append((record.t, as_unit_vector(record.embedding, f"FrameRecord.embedding of t={record.t}")))
        while self.pending and self.pending[0][0] < self.clock.eligible:
            self._admit(*self.pending.popleft())

    def _penalty(self, max_sim: torch.Tensor, min_gap: torch.Tensor) -> torch.Tensor:
        return (1.0 - self.lambda_r) * (self.w_v * max_sim + self.w_t / (min_gap + self.eps))

    def _admit(self, t: int, vec: torch.Tensor) -> None:
        if self.emb.numel() == 0:
            self.emb = torch.empty(self.k, vec.numel())
            if self.instruction is not None and self.instruction.numel() != vec.numel():
                raise ValueError(
                    f"memory 'amr_streaming': instruction embedding has dim {self.instruction.numel()} "
                    f"but frame embeddings have dim {vec.numel()}"
                )
        rel = 0.0 if self.instruction is None else float(vec @ self.instruction)
        n = self.size
        sims = self.emb[:n] @ vec
        gaps = (self.times[:n] - t).abs()
        if n < self.k:
            self._place(n, t, vec, rel, sims, gaps)
            self.size += 1
            self._refresh_own()
            return
        if n == 1:
            candidate = torch.full((1,), self.lambda_r * rel)
        else:
            candidate = self.lambda_r * rel - self._penalty(
                _leave_one_out(sims, largest=True), _leave_one_out(gaps, largest=False)
            )
        gain = candidate - self.own
        slot = int(torch.argmax(gain))
        if gain[slot] > 0:
            sims[slot], gaps[slot] = 1.0, 0.0
            self._place(slot, t, vec, rel, sims, gaps)
            self._refresh_own()

    def _place(self, slot: int, t: int, vec: torch.Tensor, rel: float, sims: torch.Tensor, gaps: torch.Tensor) -> None:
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
        eye = torch.eye(n, dtype=torch.bool)
        max_sim = self.sim[:n, :n].masked_fill(eye, -torch.inf).amax(dim=1)
        min_gap = self.gap[:n, :n].masked_fill(eye, torch.inf).amin(dim=1)
        self.own[:n] = self.lambda_r * self.rel[:n] - self._penalty(max_sim, min_gap)

    def relevance(self) -> torch.Tensor:
        """cos(e_m, e_I) of the members, in the time order of ``select``."""
        order = torch.argsort(self.times[: self.size])
        return self.rel[: self.size][order].clone()

    def select(self) -> MemorySelection:
        return MemorySelection(sorted(int(t) for t in self.times[: self.size].tolist()))

    @property
    def nbytes(self) -> int:
        tensors = [self.emb, self.rel, self.times, self.sim, self.gap, self.own, *(v for _, v in self.pending)]
        return sum(x.numel() * x.element_size() for x in tensors)
