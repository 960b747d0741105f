"""Synthetic training samples (random frames, instructions, targets)."""

from __future__ import annotations

import numpy as np

from decovln.core.actions import Action
from decovln.core.types import TrainingSample

TINY = dict(
    image_size=32, patch_size=8, vision_hidden=32, vision_layers=1, vision_heads=2,
    text_hidden=64, text_layers=2, text_heads=2, text_kv_heads=1, tokenizer_vocab_size=400,
    device="cpu",
)
INSTRUCTIONS = [
    "walk down the hall and turn left at the kitchen",
    "go past the red sofa and stop next to the table",
    "exit the bedroom, turn right and wait by the plant",
    "climb the stairs and stop at the top",
]
TARGETS = [
    [Action.MOVE_FORWARD, Action.MOVE_FORWARD, Action.TURN_LEFT, Action.MOVE_FORWARD],
    [Action.TURN_RIGHT, Action.STOP],
    [Action.TURN_LEFT, Action.TURN_LEFT, Action.MOVE_FORWARD, Action.STOP],
    [Action.STOP],
]


def make_samples(count: int = 4, memory: int = 2, size: int = 32, seed: int = 0) -> list[TrainingSample]:
    rng = np.random.default_rng(seed)
    return [
        TrainingSample(
            INSTRUCTIONS[i % 4],
            rng.integers(0, 256, (memory, size, size, 3), dtype=np.uint8),
            rng.integers(0, 256, (4, size, size, 3), dtype=np.uint8),
            TARGETS[i % 4],
            episode_id=f"s{i}",
            t=4 * i,
        )
        for i in range(count)
    ]
