"""The loop holds only the frames someone can still ask for (issue 14 item 4, bounded loop memory)."""

from __future__ import annotations

from pathlib import Path

import pytest

from decovln.core.interfaces import RECENT_FRAMES
from decovln.core.rollout import FrameHistory, RolloutHook, rollout
from decovln.core.types import FrameRecord
from decovln.pipeline.builders import memory_factory
from decovln.pipeline.graph.episodes import for_split as episodes_for
from decovln.pipeline.graph.eval import rollout_job as evaluation_job
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext
from decovln.plugins.policies.forward import ForwardPolicy
from tests.conftest import compose_config

STEPS = 24
K = 2


class Walker(ForwardPolicy):
    """``forward`` that is not ``blind``: the loop observes and remembers for it."""

    blind = False


class Held(RolloutHook):
    """Records, before every action, how many frames the loop holds and that the selection is there."""

    def __init__(self) -> None:
        self.held: list[int] = []

    def on_decision(self, slot, state, sim) -> bool:
        self.held.append(state.history.retained)
        if state.memory is not None:
            for t in state.memory.select().indices:
                assert state.history[t].t == t
        return True


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    """Parts of a forward-walking agent (one smoke env, the smoke encoder) and one episode."""
    runs = tmp_path_factory.mktemp("rollout_memory")
    cfg = compose_config(["scale=smoke", "logger=none", "policy=forward"], runs_dir=runs)
    ctx = RunContext(runs / "run", Path(cfg.paths.cache), NoLogger())
    return evaluation_job(cfg, ctx, step_limit=STEPS).build(), episodes_for(cfg, ctx, "val_unseen")[:1]


def run(loop, memory: dict, keep_all_frames: bool = False):
    parts, episodes = loop
    hook = Held()
    results = rollout(parts.sims, episodes, Walker(), memory_factory({"k": K, **memory}), parts.encoder,
                      hooks=[hook], per_step=True, step_limit=STEPS, keep_all_frames=keep_all_frames)
    return hook.held, results


@pytest.mark.parametrize("memory", [{"name": "recent"}, {"name": "amr_streaming"}, {"name": "amr", "pool_size": 4}])
def test_a_bounded_strategy_keeps_memory_flat_in_episode_length(loop, memory):
    held, results = run(loop, memory)
    assert max(r.metrics["steps"] for r in results) == STEPS
    bound = RECENT_FRAMES + memory.get("pool_size", K)
    assert max(held) <= bound + 1 < STEPS
    all_held, all_results = run(loop, memory, keep_all_frames=True)
    assert max(all_held) == STEPS  # the old behaviour: every frame, growing with the episode
    assert [r.actions for r in results] == [r.actions for r in all_results]
    assert [r.metrics for r in results] == [r.metrics for r in all_results]


def test_a_strategy_over_the_whole_history_keeps_every_frame(loop):
    held, _ = run(loop, {"name": "uniform"})
    assert max(held) == STEPS


def test_a_dropped_frame_is_named_not_silently_wrong():
    history = FrameHistory()
    for t in range(10):
        history.append(FrameRecord(t, rgb=None))  # type: ignore[arg-type]
    history.keep_only([2])
    assert [r.t for r in history.recent()] == [6, 7, 8, 9] and history[2].t == 2 and len(history) == 10
    with pytest.raises(IndexError, match="live_frames"):
        history[3]
    with pytest.raises(RuntimeError, match="needs_all_frames"):
        history.all()
