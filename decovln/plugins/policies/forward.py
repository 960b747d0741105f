"""``forward``: blind forward-until-collision baseline.

Moves forward; when the last step collided (``context.info["collided"]``) it turns instead for one
chunk. It never stops on its own unless ``stop_after`` (steps) is set, then it emits STOP at the first
decision with ``t >= stop_after``; otherwise the episode ends at the simulator's step limit.
"""

from __future__ import annotations

from collections.abc import Sequence

from decovln.core.actions import CHUNK_SIZE, Action, ActionChunk
from decovln.core.interfaces import POLICIES, Policy, PolicyContext

TURNS = {"left": Action.TURN_LEFT, "right": Action.TURN_RIGHT}


@POLICIES.register("forward")
class ForwardPolicy(Policy):
    blind = True

    def __init__(self, turn: str = "left", chunk_size: int = CHUNK_SIZE, stop_after: int | None = None) -> None:
        if turn not in TURNS:
            raise ValueError(f"policy 'forward': turn={turn!r}; valid: {', '.join(TURNS)}")
        if not 1 <= chunk_size <= CHUNK_SIZE:
            raise ValueError(f"policy 'forward': chunk_size={chunk_size} must be in 1..{CHUNK_SIZE}")
        self.turn, self.chunk_size, self.stop_after = TURNS[turn], chunk_size, stop_after

    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]:
        chunks = []
        for ctx in contexts:
            if self.stop_after is not None and ctx.t >= self.stop_after:
                chunks.append(ActionChunk((Action.STOP,)))
            elif ctx.info.get("collided"):
                chunks.append(ActionChunk((self.turn,) * self.chunk_size))
            else:
                chunks.append(ActionChunk((Action.MOVE_FORWARD,) * self.chunk_size))
        return chunks
