"""``recent``: the K newest frames older than the recent window."""

from __future__ import annotations

import torch

from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.types import FrameRecord, MemorySelection
from decovln.plugins.memory.bank import FrameClock, check_positive_int


@MEMORY.register("recent")
class RecentMemory(MemoryStrategy):
    """The last K eligible frames; holds only a frame count, and the loop only the last K + window frames."""

    needs_all_frames = False

    def __init__(self, k: int = 8, recent_window: int = 4) -> None:
        self.k = check_positive_int("recent", "k", k)
        self.clock = FrameClock("recent", recent_window)
        self.recent_window = self.clock.recent_window

    def reset(self, instruction_embedding: torch.Tensor | None) -> None:
        self.clock.reset()

    def observe(self, record: FrameRecord) -> None:
        self.clock.tick(record)

    def select(self) -> MemorySelection:
        n = self.clock.eligible
        return MemorySelection(list(range(max(0, n - self.k), n)))

    def live_frames(self) -> range:
        return range(max(0, self.clock.eligible - self.k), self.clock.count)

    @property
    def nbytes(self) -> int:
        return 0
