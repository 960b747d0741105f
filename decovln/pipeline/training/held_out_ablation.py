"""Held-out input ablation of an SFT: does a trained policy use its frames and its instruction?

Teacher-forced (the closed-loop one, ``eval.ablate``, is ``decovln.pipeline.eval_ablation``): the
held-out samples are scored with the policy's own loss and exact-chunk accuracy: as recorded, with
every frame blanked (mid-grey), with each instruction swapped for another episode's, and with the
action history emptied. A policy that has learned only the label prior scores the same on all.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from torch.utils.data import Dataset

from decovln.core.input_edits import Sample, blank_frame, swap_sample_instructions
from decovln.core.interfaces import TrainablePolicy
from decovln.core.types import EpisodeSequence, FrameRecord
from decovln.pipeline.training.fit import score_samples

VARIANTS = ("as recorded", "frames blanked", "instructions swapped", "history emptied")


def _blank(policy: TrainablePolicy, sample: Sample) -> Sample:
    """Every frame mid-grey (cached features: the policy's features of a blank frame, as the
    closed-loop ``eval.ablate=frames`` shows it)."""
    grey = lambda x: np.full_like(x, 128)
    if isinstance(sample, EpisodeSequence):
        if sample.features is None:
            return dataclasses.replace(sample, rgb=grey(sample.rgb))
        # a sequence of cached features keeps no pixels: a 64 px grey frame (the tower resizes its input)
        blank = policy.frame_features([blank_frame(FrameRecord(0, np.zeros((64, 64, 3), np.uint8)))])[0]
        return dataclasses.replace(sample, features=np.broadcast_to(blank, sample.features.shape).copy())
    if sample.recent_features is None:
        return dataclasses.replace(sample, memory_rgb=grey(sample.memory_rgb), recent_rgb=grey(sample.recent_rgb))
    blank = policy.frame_features([blank_frame(FrameRecord(0, np.zeros(sample.recent_rgb.shape[1:], np.uint8)))])[0]
    fill = lambda x: None if x is None else np.broadcast_to(blank, x.shape).copy()
    return dataclasses.replace(sample, memory_features=fill(sample.memory_features),
                               recent_features=fill(sample.recent_features))


def _is_action_sample(sample: Sample) -> bool:
    if isinstance(sample, EpisodeSequence):
        return all(d.answer is None for d in sample.decisions)
    return sample.answer is None


def spread_samples(dataset: Dataset, max_samples: int = 512) -> list[Sample]:
    """The action samples among ``max_samples`` spread evenly over ``dataset`` (the input ablation's)."""
    picks = np.unique(np.linspace(0, len(dataset) - 1, min(len(dataset), max_samples)).astype(int)) if len(dataset) else []
    samples = [s for s in (dataset[int(i)] for i in picks) if _is_action_sample(s)]
    if not samples:
        raise ValueError("spread_samples: the dataset has no action samples (samples with a text answer are left out)")
    return samples


def input_ablation(
    policy: TrainablePolicy, dataset: Dataset, max_samples: int = 512, batch_size: int = 32,
) -> dict[str, dict[str, float]]:
    """``{variant: {"loss", "chunk_accuracy"}}`` over ``max_samples`` action samples spread evenly
    over ``dataset`` (``EpisodeSequence``s: sequences, each scored over all of its decisions; emptied
    history: no executed actions in the stream)."""
    samples = spread_samples(dataset, max_samples)
    variants: dict[str, Callable[[], list[Sample]]] = {
        VARIANTS[0]: lambda: samples,
        VARIANTS[1]: lambda: [_blank(policy, s) for s in samples],
        VARIANTS[2]: lambda: swap_sample_instructions(samples),
        VARIANTS[3]: lambda: [dataclasses.replace(s, history=()) for s in samples],
    }
    return {name: score_samples(policy, make(), batch_size) for name, make in variants.items()}
