"""Reference policies: expert, random, forward-until-collision."""

from __future__ import annotations

import pytest
from policy_helpers import INSTRUCTIONS, context, episode, frames

from decovln.core.actions import CHUNK_SIZE, Action
from decovln.core.interfaces import POLICIES


def ctx(eid: str = "e", t: int = 5, **info):
    c = context(episode(eid, INSTRUCTIONS[0]), frames(0, t + 1), [])
    c.info.update(info)
    return c


def test_expert_executes_the_expert_action():
    policy = POLICIES.build({"name": "expert"})
    assert policy.needs_expert
    c = ctx()
    c.expert_action = Action.TURN_RIGHT
    assert policy.act([c])[0].actions == (Action.TURN_RIGHT,)
    with pytest.raises(ValueError, match="expert_action"):
        policy.act([ctx()])


def test_random_is_seeded_per_episode_and_step_not_per_batch():
    policy = POLICIES.build({"name": "random", "seed": 3})
    contexts = [ctx(f"e{i}", t) for i in range(6) for t in (4, 8)]
    together = [c.actions for c in policy.act(contexts)]
    assert together == [policy.act([c])[0].actions for c in contexts]
    assert together != [c.actions for c in POLICIES.build({"name": "random", "seed": 4}).act(contexts)]
    for chunk in together:
        assert len(chunk) == CHUNK_SIZE or chunk[-1] == Action.STOP
    never_stop = POLICIES.build({"name": "random", "chunk_size": 2, "probabilities": [0, 1, 1, 1]})
    assert all(len(c) == 2 and Action.STOP not in c.actions for c in never_stop.act(contexts))
    with pytest.raises(ValueError, match="probabilities"):
        POLICIES.build({"name": "random", "probabilities": [1, 0]})


def test_forward_turns_after_a_collision_and_stops_on_budget():
    policy = POLICIES.build({"name": "forward", "turn": "right", "stop_after": 100})
    free, hit, late = policy.act([ctx(collided=False), ctx(collided=True), ctx(t=100)])
    assert free.actions == (Action.MOVE_FORWARD,) * CHUNK_SIZE
    assert hit.actions == (Action.TURN_RIGHT,) * CHUNK_SIZE
    assert late.actions == (Action.STOP,)
    assert POLICIES.build({"name": "forward"}).act([ctx(t=10_000)])[0].actions[0] == Action.MOVE_FORWARD
    with pytest.raises(ValueError, match="turn"):
        POLICIES.build({"name": "forward", "turn": "up"})
