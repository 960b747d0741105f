"""Closed-loop input ablations: what a policy scores when it is denied one of its inputs.

``eval.ablate`` names one: ``frames`` (every frame the policy sees is mid-grey, without depth or
encoder embedding; the memory strategy still sees the real ones), ``memory`` (no historical memory frames), ``history`` (no executed
actions) or ``instruction`` (each episode carries another episode's instruction, for the memory
strategy too). The first three wrap the policy; the last rewrites the episodes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from decovln.core.actions import ActionChunk
from decovln.core.interfaces import Policy, PolicyContext
from decovln.core.types import Episode, FrameRecord

ABLATIONS = ("frames", "memory", "history", "instruction")


def check_ablation(name: str | None) -> str | None:
    if name is not None and name not in ABLATIONS:
        raise ValueError(f"eval.ablate={name!r}; valid: null, {', '.join(ABLATIONS)}")
    return name


def blank_frame(record: FrameRecord) -> FrameRecord:
    """The record with nothing to see: mid-grey RGB, no depth, no encoder embedding or depth estimate."""
    return dataclasses.replace(record, rgb=np.full_like(record.rgb, 128), depth=None, embedding=None, depth_estimate=None)


class AblatedPolicy(Policy):
    """Delegates to ``policy`` with one input removed from every context."""

    def __init__(self, policy: Policy, ablate: str) -> None:
        if check_ablation(ablate) in (None, "instruction"):
            raise ValueError(f"AblatedPolicy ablates frames, memory or history, not {ablate!r}")
        self.policy, self.ablate = policy, ablate
        self.needs_expert, self.sees_every_frame = policy.needs_expert, policy.sees_every_frame

    def reset(self, batch_size: int) -> None:
        self.policy.reset(batch_size)

    def end_episode(self, episode_id: str) -> None:
        self.policy.end_episode(episode_id)

    def _ablated(self, c: PolicyContext) -> PolicyContext:
        if self.ablate == "frames":
            return dataclasses.replace(c, memory=[blank_frame(r) for r in c.memory], recent=[blank_frame(r) for r in c.recent])
        if self.ablate == "memory":
            return dataclasses.replace(c, memory=[], memory_token_mask=None)
        return dataclasses.replace(c, actions=())

    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]:
        return self.policy.act([self._ablated(c) for c in contexts])


def ablated_policy(policy: Policy, ablate: str | None) -> Policy:
    """``policy`` wrapped for a policy-side ablation; unchanged for none and for ``instruction``
    (which rewrites the episodes instead, ``swap_instructions``)."""
    return policy if check_ablation(ablate) in (None, "instruction") else AblatedPolicy(policy, ablate)


def swap_instructions(episodes: Sequence[Episode]) -> list[Episode]:
    """Each episode with the instruction of the episode half the list away (never its own, when
    there are two or more)."""
    shift = max(1, len(episodes) // 2)
    return [dataclasses.replace(e, instruction=episodes[(i + shift) % len(episodes)].instruction)
            for i, e in enumerate(episodes)]
