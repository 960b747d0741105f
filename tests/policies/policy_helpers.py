"""Tiny VLM options and synthetic policy contexts (random frames, real instructions)."""

from __future__ import annotations

import numpy as np

from decovln.core.interfaces import PolicyContext
from decovln.core.types import AgentState, Episode, FrameRecord, Goal, Instruction

INSTRUCTIONS = [
    "walk down the hall and turn left at the kitchen",
    "go past the red sofa and stop next to the table",
    "exit the bedroom, turn right and wait by the plant",
]
TINY = dict(
    image_size=32, patch_size=8, vision_hidden=32, vision_layers=1, vision_heads=2,
    text_hidden=64, text_layers=2, text_heads=2, text_kv_heads=1, tokenizer_vocab_size=400,
    device="cpu",
)


def episode(eid: str, text: str) -> Episode:
    return Episode(eid, 0, "scene", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [Goal([1.0, 0.0, 1.0])],
                   [[0.0, 0.0, 0.0]], Instruction(text))


def frames(seed: int, count: int, size: int = 32) -> list[FrameRecord]:
    rng = np.random.default_rng(seed)
    return [FrameRecord(t, rng.integers(0, 256, (size, size, 3), dtype=np.uint8)) for t in range(count)]


def context(ep: Episode, history: list[FrameRecord], memory: list[int], mask=None) -> PolicyContext:
    """Decision at the last frame of ``history``: recent = last 4, memory = ``history[i]``."""
    return PolicyContext(ep, history[-1].t, AgentState(np.zeros(2), 0.0), [history[i] for i in memory],
                         history[-4:], memory_token_mask=mask)
