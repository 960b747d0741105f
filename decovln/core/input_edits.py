"""One input taken away or replaced: a blank frame, and instructions swapped between episodes or
between training samples. The closed-loop ablation (``eval.ablate``,
``decovln.pipeline.eval_ablation``), the held-out ablation of an SFT
(``decovln.pipeline.training.held_out_ablation``) and a policy's instruction contrast use them."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from decovln.core.types import Episode, EpisodeSequence, FrameRecord, TrainingSample

Sample = TrainingSample | EpisodeSequence


def blank_frame(record: FrameRecord) -> FrameRecord:
    """The record with nothing to see: mid-grey RGB, no depth, no encoder embedding or depth estimate."""
    return dataclasses.replace(record, rgb=np.full_like(record.rgb, 128), depth=None, embedding=None, depth_estimate=None)


def swap_instructions(episodes: Sequence[Episode]) -> list[Episode]:
    """Each episode with the instruction of the episode half the list away (never its own, when
    there are two or more)."""
    shift = max(1, len(episodes) // 2)
    return [dataclasses.replace(e, instruction=episodes[(i + shift) % len(episodes)].instruction)
            for i, e in enumerate(episodes)]


def swap_sample_instructions(samples: Sequence[Sample]) -> list[Sample]:
    """Each sample gets the instruction of the next sample from another episode (cyclically)."""
    out = []
    for i, s in enumerate(samples):
        other = next((o for o in (*samples[i + 1:], *samples[:i]) if o.episode_id != s.episode_id), s)
        out.append(dataclasses.replace(s, instruction=other.instruction))
    return out
