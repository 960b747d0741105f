"""The shortest_path expert: success on held-out scenes with noise off, and recovery off the path."""

from __future__ import annotations

import numpy as np
import pytest

from decovln.core import geometry
from decovln.core.actions import Action
from decovln.core.interfaces import EXPERTS
from decovln.core.types import AgentState, Episode, Goal, Instruction
from decovln.plugins.experts.shortest_path import ShortestPathExpert
from decovln.plugins.simulators.houses.env import HousesEnv


@pytest.fixture(scope="module")
def env():
    e = HousesEnv(resolution=32, num_train_scenes=1, num_val_unseen_scenes=4, seed=0)
    yield e
    e.close()


def _episodes(env: HousesEnv, n: int, seed: int = 0) -> list[Episode]:
    rng = np.random.default_rng(seed)
    out = []
    scenes = env.scene_ids("val_unseen")
    while len(out) < n:
        scene = scenes[len(out) % len(scenes)]
        env.load_scene(scene)
        start, goal = env.sample_navigable_point(rng), env.sample_navigable_point(rng)
        path = env.shortest_path(start, goal)
        if len(path) < 2 or not 3.0 <= np.linalg.norm(np.diff(path, axis=0), axis=1).sum() <= 15.0:
            continue
        out.append(Episode(str(len(out)), 0, scene, geometry.xy_to_position(start),
                           geometry.heading_to_quaternion(float(rng.uniform(-np.pi, np.pi))),
                           [Goal(geometry.xy_to_position(path[-1]))], [geometry.xy_to_position(p) for p in path],
                           Instruction("go")))
    return out


def _run(env: HousesEnv, expert: ShortestPathExpert, episode: Episode, detour_at: int | None = None,
         rng: np.random.Generator | None = None) -> dict:
    env.reset(options={"episode": episode})
    done, t = False, 0
    while not done:
        if t == detour_at:
            env.set_agent_state(AgentState(env.sample_navigable_point(rng), float(rng.uniform(-np.pi, np.pi))))
        _, _, terminated, truncated, info = env.step(expert.next_action(env, env.agent_state, episode))
        done, t = terminated or truncated, t + 1
    return info


def test_registered():
    assert isinstance(EXPERTS.build({"name": "shortest_path", "goal_radius": 0.5}), ShortestPathExpert)


def test_success_on_val_unseen(env):
    expert = ShortestPathExpert()
    infos = [_run(env, expert, ep) for ep in _episodes(env, 24)]
    success = np.mean([i["success"] for i in infos])
    assert success >= 0.98, success
    assert np.mean([i["metrics"]["spl"] for i in infos]) > 0.9


def test_recovers_from_off_path_states(env):
    expert = ShortestPathExpert()
    rng = np.random.default_rng(3)
    infos = [_run(env, expert, ep, detour_at=6, rng=rng) for ep in _episodes(env, 8, seed=1)]
    assert np.mean([i["success"] for i in infos]) >= 0.98


def test_stops_at_the_goal(env):
    ep = _episodes(env, 1, seed=2)[0]
    env.reset(options={"episode": ep})
    goal = geometry.position_to_xy(ep.goal_position)
    assert ShortestPathExpert().next_action(env, AgentState(goal, 0.0), ep) == Action.STOP
