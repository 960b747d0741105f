"""Input ablation: does a trained policy use its frames and its instruction?

The held-out samples are scored three times with the policy's own loss and exact-chunk accuracy:
as recorded, with every frame blanked (mid-grey), and with each instruction swapped for another
episode's. A policy that has learned only the label prior scores the same on all three.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from torch.utils.data import Dataset

from decovln.core.interfaces import TrainablePolicy
from decovln.core.training.fit import score_samples
from decovln.core.types import TrainingSample

VARIANTS = ("as recorded", "frames blanked", "instructions swapped")


def _blank(sample: TrainingSample) -> TrainingSample:
    grey = lambda x: np.full_like(x, 128)
    return dataclasses.replace(sample, memory_rgb=grey(sample.memory_rgb), recent_rgb=grey(sample.recent_rgb))


def _swapped(samples: Sequence[TrainingSample]) -> list[TrainingSample]:
    """Each sample gets the instruction of the next sample from another episode (cyclically)."""
    out = []
    for i, s in enumerate(samples):
        other = next((o for o in (*samples[i + 1:], *samples[:i]) if o.episode_id != s.episode_id), s)
        out.append(dataclasses.replace(s, instruction=other.instruction))
    return out


def input_ablation(
    policy: TrainablePolicy, dataset: Dataset, max_samples: int = 512, batch_size: int = 32,
) -> dict[str, dict[str, float]]:
    """``{variant: {"loss", "chunk_accuracy"}}`` over the first ``max_samples`` action samples."""
    samples = [dataset[i] for i in range(min(len(dataset), max_samples))]
    samples = [s for s in samples if s.answer is None]
    if not samples:
        raise ValueError("input_ablation: the dataset has no action samples")
    variants: dict[str, Callable[[], list[TrainingSample]]] = {
        VARIANTS[0]: lambda: samples,
        VARIANTS[1]: lambda: [_blank(s) for s in samples],
        VARIANTS[2]: lambda: _swapped(samples),
    }
    return {name: score_samples(policy, make(), batch_size) for name, make in variants.items()}
