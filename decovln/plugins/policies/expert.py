"""``expert``: the oracle upper bound; executes the expert's next action, one per decision."""

from __future__ import annotations

from collections.abc import Sequence

from decovln.core.actions import ActionChunk
from decovln.core.interfaces import POLICIES, Policy, PolicyContext


@POLICIES.register("expert")
class ExpertPolicy(Policy):
    needs_expert = True

    def act(self, contexts: Sequence[PolicyContext]) -> list[ActionChunk]:
        chunks = []
        for ctx in contexts:
            if ctx.expert_action is None:
                raise ValueError(
                    f"policy 'expert': episode {ctx.episode.episode_id} t={ctx.t} has no expert_action; "
                    "the loop fills it when policy.needs_expert is true"
                )
            chunks.append(ActionChunk((ctx.expert_action,)))
        return chunks
