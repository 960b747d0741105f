"""Closed-loop input ablation (``eval.ablate``): the wrapped policy sees exactly one input removed."""

import numpy as np
import pytest

from decovln.core.actions import Action, ActionChunk
from decovln.core.input_edits import swap_instructions
from decovln.core.interfaces import Policy, PolicyContext
from decovln.core.types import AgentState, Episode, FrameRecord, Goal, Instruction
from decovln.pipeline.eval_ablation import AblatedPolicy, check_ablation


class Recorder(Policy):
    def __init__(self):
        self.seen: list[PolicyContext] = []

    def act(self, contexts):
        self.seen.extend(contexts)
        return [ActionChunk((Action.MOVE_FORWARD,)) for _ in contexts]


def episode(i: int) -> Episode:
    return Episode(f"ep{i}", 0, "scene", [0, 0, 0], [0, 0, 0, 1], [Goal([1, 0, 1])], [[0, 0, 0]], Instruction(f"go {i}"))


def context() -> PolicyContext:
    frames = [FrameRecord(t, np.full((8, 8, 3), t, np.uint8), depth=np.ones((8, 8, 1), np.float32),
                          embedding=np.ones(4, np.float32)) for t in range(6)]
    return PolicyContext(episode(0), 5, AgentState(np.zeros(2), 0.0), frames[:2], frames[2:], actions=(1, 2, 1, 1, 3),
                         memory_token_mask=np.ones((2, 4), bool))


@pytest.mark.parametrize("ablate", ["frames", "memory", "history"])
def test_one_input_is_removed_and_the_rest_kept(ablate):
    inner = Recorder()
    AblatedPolicy(inner, ablate).act([context()])
    seen, original = inner.seen[0], context()
    frames_grey = all((r.rgb == 128).all() and r.depth is None and r.embedding is None for r in (*seen.memory, *seen.recent))
    assert frames_grey == (ablate == "frames")
    assert (len(seen.memory) == 0) == (ablate == "memory") and (seen.memory_token_mask is None) == (ablate == "memory")
    assert (seen.actions == ()) == (ablate == "history")
    assert len(seen.recent) == len(original.recent) and seen.episode.instruction == original.episode.instruction


def test_swapped_instructions_are_never_the_episodes_own():
    episodes = [episode(i) for i in range(5)]
    swapped = swap_instructions(episodes)
    assert [e.episode_id for e in swapped] == [e.episode_id for e in episodes]
    assert all(s.instruction != e.instruction for s, e in zip(swapped, episodes))
    assert sorted(s.instruction.instruction_text for s in swapped) == sorted(e.instruction.instruction_text for e in episodes)


def test_unknown_ablation_names_the_option():
    with pytest.raises(ValueError, match="eval.ablate"):
        check_ablation("colour")
    assert check_ablation(None) is None
