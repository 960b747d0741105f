"""Correction data at smoke scale with real parts: houses scenes, shortest-path expert, the one loop.

The agent is driven off the reference path deterministically by the ``forward`` policy (straight
ahead from the start heading, a turn after a collision), so DM grows as the path bends away.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from decovln.core.interfaces import CORRECTIONS, SIMULATORS, StepLabel
from decovln.core.rollout import rollout
from decovln.pipeline.builders import rollout_parts
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph.correction import (
    CorrectionHook,
    CorrectionSamples,
    collect_corrections,
    collection_stats,
    count_pairs,
    read_pairs,
    reference_xy,
)
from decovln.pipeline.graph.episodes import for_split as episodes_for
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.parallel import RolloutJob
from decovln.pipeline.tasks import RunContext
from tests.conftest import compose_config

FORWARD = {"name": "forward", "stop_after": 48}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    runs = tmp_path_factory.mktemp("correction_runs")
    cfg = compose_config(["scale=smoke", "logger=none", "memory=uniform"], runs_dir=runs)
    ctx = RunContext(runs / "run", Path(cfg.paths.cache), NoLogger())
    return cfg, ctx, episodes_for(cfg, ctx, "train")


def parts(cfg, hook, policy=FORWARD, num_envs=2):
    return rollout_parts(resolved_dict(cfg.simulator), resolved_dict(cfg.memory), policy, num_envs, expert=resolved_dict(cfg.expert),
                         hooks=[hook], per_step=True)


def make_hook(cfg, strategy, root, iteration=1):
    return CorrectionHook(strategy, iteration, root, resolved_dict(cfg.expert))


def run(cfg, hook, episodes, policy=FORWARD):
    p = parts(cfg, hook, policy)
    return rollout(p.sims, episodes, p.policy, p.make_memory, expert=p.expert, hooks=p.hooks, per_step=True)


def test_trust_region_stores_exactly_the_deviated_steps_and_aborts_beyond_tau(setup, tmp_path):
    cfg, _, episodes = setup
    tau, tol = 1.0, 0.1
    strategy = CORRECTIONS.build({"name": "trust_region", "tau": tau, "on_path_tolerance": tol})
    results = run(cfg, make_hook(cfg, strategy, tmp_path), episodes)
    sim = SIMULATORS.build(resolved_dict(cfg.simulator))
    by_id = {e.episode_id: e for e in episodes}
    stored_any = aborted_any = False
    for r in results:
        episode = by_id[r.episode_id]
        sim.load_scene(episode.scene_id)
        dm = [sim.distance_to_path(xy, reference_xy(episode)) for xy in r.trajectory]
        beyond = next((t for t, d in enumerate(dm) if d > tau), None)
        if beyond is not None and beyond <= len(r.actions):
            assert r.aborted and len(r.actions) == beyond  # aborted at the first step beyond tau
            aborted_any = True
        else:
            assert not r.aborted
        checked = dm[: len(r.actions) + (1 if r.aborted else 0)]
        expected = [t for t, d in enumerate(checked) if tol < d <= tau]
        folder = tmp_path / "episodes" / r.episode_id.replace("/", "__")
        pairs = read_pairs(folder) if expected else []
        assert [p.t for p in pairs] == expected
        assert all(tol < p.distance_to_path <= tau and p.target and p.target[0] == p.expert_action for p in pairs)
        stored_any = stored_any or bool(expected)
    assert stored_any and aborted_any


def test_dagger_beta_schedule_and_expert_labels(setup, tmp_path):
    cfg, _, episodes = setup
    dagger = CORRECTIONS.build({"name": "dagger", "p": 0.5, "iterations": 3, "seed": 0})
    assert [dagger.beta(i) for i in (1, 2, 3)] == [0.5, 0.25, 0.125]
    assert dagger.label(0.0) == dagger.label(50.0) == StepLabel.STORE
    for i in (1, 2, 3):
        coins = [dagger.expert_acts(i, f"ep{e}", t) for e in range(20) for t in range(100)]
        assert abs(np.mean(coins) - dagger.beta(i)) < 0.03
        assert coins == [dagger.expert_acts(i, f"ep{e}", t) for e in range(20) for t in range(100)]
    streamvln = CORRECTIONS.build({"name": "dagger", "p": 0.0, "iterations": 1})
    assert not any(streamvln.expert_acts(1, "ep", t) for t in range(200))

    always = CORRECTIONS.build({"name": "dagger", "p": 1.0, "iterations": 1})  # beta = 1: the expert drives
    results = run(cfg, make_hook(cfg, always, tmp_path), episodes[:2])
    for r in results:
        pairs = read_pairs(tmp_path / "episodes" / r.episode_id.replace("/", "__"))
        assert [p.t for p in pairs] == list(range(len(r.actions)))  # every visited state is labelled
        assert r.actions == [int(p.expert_action) for p in pairs]  # and the expert's action was executed
    assert all(r.metrics["sr"] == 1.0 for r in results)


def test_budget_is_exact_and_pairs_round_trip(setup, tmp_path):
    cfg, _, episodes = setup
    strategy = CORRECTIONS.build({"name": "dagger", "p": 0.0, "iterations": 1})
    hook = make_hook(cfg, strategy, tmp_path)
    job = RolloutJob(rollout_parts, dict(simulator=resolved_dict(cfg.simulator), memory=resolved_dict(cfg.memory), policy=FORWARD,
                                         num_envs=2, expert=resolved_dict(cfg.expert), hooks=[hook], per_step=True))
    budget = 61  # not a multiple of anything the episodes give
    assert collect_corrections(job, tmp_path, episodes, budget, num_workers=1, round_episodes=1) == budget
    assert count_pairs(tmp_path) == budget
    samples = CorrectionSamples([tmp_path])
    assert len(samples) == budget
    stats = collection_stats(tmp_path, stats_tau=3.0, on_path_tolerance=0.1)
    assert stats["pairs"] == budget and stats["steps"] == budget and stats["stored_fraction"] == 1.0
    assert sum(stats["dm_histogram"]["counts"]) == budget

    sim = SIMULATORS.build(resolved_dict(cfg.simulator))
    by_id = {e.episode_id: e for e in episodes}
    for i in (0, budget // 2, budget - 1):
        _, _, pair = samples.index[i]
        sample = samples[i]
        episode = by_id[pair.episode_id]
        sim.reset(options={"episode": episode})
        frame = sim.render_frame(pair.state)["rgb"]
        assert np.array_equal(sample.recent_rgb[-1], frame)  # the stored frame is the one seen at s_t
        assert sample.target == pair.target and sample.t == pair.t
        assert sample.target[0] == sim_expert_action(cfg, sim, pair, episode)
        assert len(sample.memory_rgb) == len(pair.memory) and len(sample.recent_rgb) == min(4, pair.t + 1)


def sim_expert_action(cfg, sim, pair, episode):
    from decovln.core.interfaces import EXPERTS

    return EXPERTS.build(resolved_dict(cfg.expert)).next_action(sim, pair.state, episode)


def test_pairs_per_episode_are_capped_and_capped_episodes_are_not_aborts(setup, tmp_path):
    cfg, _, episodes = setup
    strategy = CORRECTIONS.build({"name": "trust_region", "tau": 50.0, "on_path_tolerance": 0.0})
    hook = CorrectionHook(strategy, 1, tmp_path, resolved_dict(cfg.expert), max_pairs_per_episode=3)
    run(cfg, hook, episodes)
    stats = collection_stats(tmp_path, 50.0, 0.0)
    assert stats["pairs"] <= 3 * len(episodes) and stats["capped_rate"] > 0
    assert stats["abort_rate"] == 0.0  # nothing left the (huge) region: every early end was the cap
    for folder in (tmp_path / "episodes").iterdir():
        assert len(read_pairs(folder)) <= 3
    with pytest.raises(ValueError, match="max_pairs_per_episode"):
        CorrectionHook(strategy, 1, tmp_path, resolved_dict(cfg.expert), max_pairs_per_episode=0)
