"""``random``: i.i.d. random actions, a blind lower bound.

Each decision draws from a generator seeded by ``(seed, episode_id, t)``, so results do not depend
on batching or eval sharding. A drawn STOP ends the chunk (and the episode).
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from decovln.core.actions import CHUNK_SIZE, Action, ActionChunk
from decovln.core.interfaces import POLICIES, Policy, PolicyContext


@POLICIES.register("random")
class RandomPolicy(Policy):
    """``probabilities`` of ``[STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT]`` (default uniform)."""

    blind = True

    def __init__(
        self, seed: int = 0, chunk_size: int = CHUNK_SIZE, probabilities: Sequence[float] = (0.25,) * 4
    ) -> None:
        if not 1 <= chunk_size <= CHUNK_SIZE:
            raise ValueError(f"policy 'random': chunk_size={chunk_size} must be in 1..{CHUNK_SIZE}")
        p = np.asarray(probabilities, dtype=np.float64)
        if p.shape != (4,) or (p < 0).any() or p.sum() <= 0:
            raise ValueError(
                f"policy 'random': probabilities={list(probabilities)} must be 4 non-negative weights "
                "for [STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT]"
            )
        self.seed, self.chunk_size, self.p = seed, chunk_size, p / p.sum()

    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]:
        chunks = []
        for ctx in contexts:
            rng = np.random.default_rng([self.seed, zlib.crc32(ctx.episode.episode_id.encode()), ctx.t])
            actions: list[Action] = []
            for a in rng.choice(4, size=self.chunk_size, p=self.p):
                actions.append(Action(int(a)))
                if actions[-1] == Action.STOP:
                    break
            chunks.append(ActionChunk(tuple(actions)))
        return chunks
