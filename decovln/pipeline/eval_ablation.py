"""Closed-loop input ablation (``eval.ablate``): what a policy scores in evaluation when it is denied
one of its inputs (the teacher-forced one of an SFT: ``decovln.pipeline.training.held_out_ablation``).

``eval.ablate`` names one: ``frames`` (every frame the policy sees is mid-grey, without depth or
encoder embedding; the memory strategy still sees the real ones), ``memory`` (no historical memory frames), ``history`` (no executed
actions) or ``instruction`` (each episode carries another episode's instruction, for the memory
strategy too). The first three wrap the policy; the last rewrites the episodes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from decovln.core.actions import ActionChunk
from decovln.core.input_edits import blank_frame
from decovln.core.interfaces import Policy, PolicyContext

ABLATIONS = ("frames", "memory", "history", "instruction")


def check_ablation(name: str | None) -> str | None:
    if name is not None and name not in ABLATIONS:
        raise ValueError(f"eval.ablate={name!r}; valid: null, {', '.join(ABLATIONS)}")
    return name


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
    (which rewrites the episodes instead, ``decovln.core.input_edits.swap_instructions``)."""
    return policy if check_ablation(ablate) in (None, "instruction") else AblatedPolicy(policy, ablate)
