"""Pieces shared by the memory strategies: the frame clock, eligibility and an embedding bank.

A strategy sees every frame of the episode through ``observe`` (``record.t`` = 0, 1, 2, ...). The
current frame and the ``recent_window - 1`` frames before it go to the policy separately, so the
memory only ever chooses among frames with ``t <= t_current - recent_window``.
"""

from __future__ import annotations

import numpy as np
import torch

from decovln.core.types import FrameRecord


def check_positive_int(strategy: str, option: str, value: object, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"memory {strategy!r}: option '{option}' must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_unit_interval(strategy: str, option: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"memory {strategy!r}: option '{option}' must be a number in [0, 1], got {value!r}")
    return float(value)


class FrameClock:
    """Counts observed frames and knows how many of them are eligible for the memory."""

    def __init__(self, strategy: str, recent_window: int) -> None:
        self.strategy = strategy
        self.recent_window = check_positive_int(strategy, "recent_window", recent_window, minimum=0)
        self.count = 0

    def reset(self) -> None:
        self.count = 0

    def tick(self, record: FrameRecord) -> None:
        """Advance by one frame; frames must arrive in order 0, 1, 2, ... within an episode."""
        if record.t != self.count:
            raise ValueError(
                f"memory {self.strategy!r}: expected frame t={self.count} (frames arrive in order from 0 "
                f"after reset), got t={record.t}"
            )
        self.count += 1

    @property
    def eligible(self) -> int:
        """Number of frames (``t = 0 .. eligible-1``) older than the recent window."""
        return max(0, self.count - self.recent_window)


def as_unit_vector(value: np.ndarray | torch.Tensor, what: str) -> torch.Tensor:
    """A flat float32 unit-norm tensor from a numpy or torch vector."""
    vec = torch.as_tensor(np.asarray(value) if not isinstance(value, torch.Tensor) else value)
    vec = vec.detach().to(torch.float32).reshape(-1)
    norm = torch.linalg.vector_norm(vec)
    if not torch.isfinite(norm) or norm == 0:
        raise ValueError(f"{what} must be a finite non-zero vector")
    return vec / norm


class EmbeddingBank:
    """Growing ``[N, d]`` matrix of frame embeddings with their instruction relevance, filled per frame.

    ``keep_last`` bounds storage to the most recent rows (older rows are dropped in amortised O(1)).
    """

    def __init__(self, strategy: str, keep_last: int | None = None) -> None:
        self.strategy = strategy
        self.keep_last = keep_last
        self.clear(None)

    def clear(self, instruction: torch.Tensor | None) -> None:
        self.instruction = instruction
        self.start = 0  # t of row 0
        self.length = 0
        self.emb = torch.empty(0, 0)
        self.rel = torch.empty(0)

    def append(self, record: FrameRecord) -> None:
        if record.embedding is None:
            raise ValueError(
                f"memory {self.strategy!r} needs frame embeddings: FrameRecord.embedding of t={record.t} is None "
                f"(encode frames with the encoder before observe)"
            )
        vec = as_unit_vector(record.embedding, f"FrameRecord.embedding of t={record.t}")
        if self.emb.numel() == 0:
            self.emb = torch.empty(16, vec.numel())
            self.rel = torch.empty(16)
            if self.instruction is not None and self.instruction.numel() != vec.numel():
                raise ValueError(
                    f"memory {self.strategy!r}: instruction embedding has dim {self.instruction.numel()} "
                    f"but frame embeddings have dim {vec.numel()}"
                )
        elif vec.numel() != self.emb.shape[1]:
            raise ValueError(f"memory {self.strategy!r}: frame t={record.t} embedding dim {vec.numel()} != {self.emb.shape[1]}")
        if self.length == len(self.emb):
            self._make_room()
        self.emb[self.length] = vec
        self.rel[self.length] = 0.0 if self.instruction is None else float(vec @ self.instruction)
        self.length += 1

    def _make_room(self) -> None:
        if self.keep_last is not None and self.length > 2 * self.keep_last:
            drop = self.length - self.keep_last
            self.emb[: self.keep_last] = self.emb[drop : self.length].clone()
            self.rel[: self.keep_last] = self.rel[drop : self.length].clone()
            self.start += drop
            self.length = self.keep_last
            return
        grow = max(16, len(self.emb))
        self.emb = torch.cat([self.emb, torch.empty(grow, self.emb.shape[1])])
        self.rel = torch.cat([self.rel, torch.empty(grow)])

    def rows(self, t_from: int, t_to: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Embeddings and relevance of frames ``t_from <= t < t_to`` (views, no copy)."""
        if t_from < self.start:
            raise IndexError(f"frame t={t_from} was dropped (bank keeps t >= {self.start})")
        a, b = t_from - self.start, t_to - self.start
        return self.emb[a:b], self.rel[a:b]

    @property
    def nbytes(self) -> int:
        return self.emb.numel() * self.emb.element_size() + self.rel.numel() * self.rel.element_size()
