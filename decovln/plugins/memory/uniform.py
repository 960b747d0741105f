"""``uniform``: K frames spaced evenly over the eligible history, as StreamVLN samples its slow memory."""

from __future__ import annotations

import torch

from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.types import FrameRecord, MemorySelection
from decovln.plugins.memory.bank import FrameClock, check_positive_int


def uniform_indices(n: int, k: int) -> list[int]:
    """``k`` evenly spaced integers over ``0 .. n-1`` including both ends (all of them if ``k >= n``)."""
    if k >= n:
        return list(range(n))
    if k == 1:
        return [n - 1]
    # round(i * (n-1) / (k-1)) in exact integer arithmetic (half rounds up); distinct since the step >= 1
    return [(2 * i * (n - 1) + (k - 1)) // (2 * (k - 1)) for i in range(k)]


@MEMORY.register("uniform")
class UniformMemory(MemoryStrategy):
    """Evenly spaced frames over all frames older than the recent window; holds only a frame count."""

    def __init__(self, k: int = 8, recent_window: int = 4) -> None:
        self.k = check_positive_int("uniform", "k", k)
        self.clock = FrameClock("uniform", recent_window)
        self.recent_window = self.clock.recent_window

    def reset(self, instruction_embedding: torch.Tensor | None) -> None:
        self.clock.reset()

    def observe(self, record: FrameRecord) -> None:
        self.clock.tick(record)

    def select(self) -> MemorySelection:
        return MemorySelection(uniform_indices(self.clock.eligible, self.k))

    @property
    def nbytes(self) -> int:
        return 0
