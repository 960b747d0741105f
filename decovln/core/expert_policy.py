"""The expert-following policy: the oracle upper bound, and what core rolls for demonstrations and
ground truth (built directly, so core relies on no registered name); registered as ``expert``
by ``decovln.plugins.policies``. It executes the expert's next action, one per decision.

``noise`` > 0 perturbs it as in DART: at each decision, with that probability, the expert executes
a random move (forward, left or right, repeated 1..``noise_length`` times) instead of its own action.
The loop still records the expert's label of every state it asked about, so demonstrations show
the states a learned policy drifts into and the expert's way back from them. Draws are seeded by
(``seed``, episode id, t): an episode's perturbations do not depend on the worker that runs it.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from decovln.core.actions import Action, ActionChunk
from decovln.core.interfaces import Policy, PolicyContext

NOISE_ACTIONS = (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT)


class ExpertPolicy(Policy):
    needs_expert = True
    blind = True

    def __init__(self, noise: float = 0.0, noise_length: int = 1, seed: int = 0) -> None:
        if not 0.0 <= noise < 1.0:
            raise ValueError(f"policy 'expert': noise={noise} must be in [0, 1)")
        if noise_length < 1:
            raise ValueError(f"policy 'expert': noise_length={noise_length} must be >= 1")
        self.noise, self.noise_length, self.seed = float(noise), int(noise_length), int(seed)

    def _perturbation(self, ctx: PolicyContext) -> ActionChunk | None:
        if self.noise == 0.0:
            return None
        rng = np.random.default_rng([self.seed, zlib.crc32(ctx.episode.episode_id.encode()), ctx.t])
        if rng.random() >= self.noise:
            return None
        action = NOISE_ACTIONS[int(rng.integers(len(NOISE_ACTIONS)))]
        return ActionChunk((action,) * int(rng.integers(1, self.noise_length + 1)))

    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]:
        chunks = []
        for ctx in contexts:
            if ctx.expert_action is None:
                raise ValueError(
                    f"policy 'expert': episode {ctx.episode.episode_id} t={ctx.t} has no expert_action; "
                    "the loop fills it when policy.needs_expert is true"
                )
            perturbed = self._perturbation(ctx) if ctx.expert_action != Action.STOP else None
            chunks.append(perturbed or ActionChunk((ctx.expert_action,)))
        return chunks
