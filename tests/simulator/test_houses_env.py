"""The gymnasium env: checker, actions, sliding, noise, episodes, errors, vectorised rollouts."""

from __future__ import annotations

import dataclasses
import functools
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from decovln.core import geometry
from decovln.core.rollout import score_episode
from decovln.core.types import AgentState, Episode, EpisodeError, Goal, Instruction
from decovln.plugins.simulators.houses.env import HousesEnv


def _episode(env: HousesEnv, scene: str, start, goal, eid: str = "0", heading: float = 0.0) -> Episode:
    env.load_scene(scene)
    path = env.shortest_path(start, goal)
    return Episode(eid, 0, scene, geometry.xy_to_position(start), geometry.heading_to_quaternion(heading),
                   [Goal(geometry.xy_to_position(goal))], [geometry.xy_to_position(p) for p in path],
                   Instruction("go"))


def test_env_checker(make_env):
    check_env(make_env(), skip_render_check=True)


def test_gymnasium_id():
    env = gym.make("DecoVLN/Houses-v0", resolution=32, num_train_scenes=1, num_val_unseen_scenes=0)
    obs, _ = env.reset(seed=0)
    assert obs["rgb"].shape == (32, 32, 3)
    env.close()


def test_actions_and_info(env):
    obs, info = env.reset(seed=3)
    assert set(obs) == {"rgb", "depth", "pose", "heading", "step"}
    assert obs["depth"].dtype == np.float32 and obs["pose"].dtype == np.float32
    for key in ("distance_to_goal", "path_length", "collided", "stopped", "success", "oracle_success", "steps",
                "position"):
        assert key in info
    h0 = env.agent_state.heading
    env.step(2)
    assert math.isclose(geometry.wrap_angle(env.agent_state.heading - h0), math.radians(15), abs_tol=1e-9)
    env.step(3)
    env.step(3)
    assert math.isclose(geometry.wrap_angle(env.agent_state.heading - h0), -math.radians(15), abs_tol=1e-9)
    obs, _, terminated, truncated, info = env.step(0)
    assert terminated and not truncated and info["stopped"]
    assert info["steps"] == 4 and obs["step"] == 4
    assert len(env.trajectory) == 5
    m = info["metrics"]
    assert set(m) >= {"ne", "os", "sr", "spl", "ndtw", "sdtw", "path_length", "steps"}
    assert m["ne"] == pytest.approx(info["distance_to_goal"])
    assert m == score_episode(env.episode, env.trajectory, env, True, 4)  # the evaluation's metric


def test_info_metrics_use_the_dense_expert_locations(make_env):
    env = make_env()
    env.reset(seed=0)
    episode = env.episode
    walked = [env.step(a)[4] for a in (1, 1, 2, 1)][-1]
    assert walked["steps"] == 4
    dense = dataclasses.replace(episode, info={**episode.info, "gt_locations": [
        geometry.xy_to_position(xy, episode.start_position[1]) for xy in env.trajectory]})
    env.reset(options={"episode": dense})
    for a in (1, 1, 2, 1):
        env.step(a)
    info = env.step(0)[4]
    assert info["metrics"]["ndtw"] == pytest.approx(1.0)  # it walked exactly its dense reference


def test_max_steps_truncates(make_env):
    env = make_env(max_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(2)
    assert truncated and not terminated and "metrics" in info


def test_collisions_slide_along_walls(env):
    sem = env.load_scene("train_000")
    room = sem.rooms[0]
    x0, y0, x1, y1 = room.bounds
    y = y0 + 0.35  # 0.05 m half wall + 0.18 m radius: free, a 0.25 m step south is not
    for x in np.arange(x0 + 0.5, x1 - 0.5, 0.05):
        if all(env.grid.is_free((x + dx, y)) for dx in np.arange(0, 0.5, 0.05)) and env.is_navigable((x, y)):
            break
    else:
        pytest.skip("no free stretch along the south wall of room 0")
    env.reset(options={"episode": _episode(env, "train_000", (x, y), env.sample_navigable_point(np.random.default_rng(0)))})
    env.set_agent_state(AgentState(np.array([x, y]), math.radians(-60)))
    _, _, _, _, info = env.step(1)
    assert info["collided"]
    pos = env.agent_state.position
    assert pos[1] == pytest.approx(y) and pos[0] == pytest.approx(x + 0.25 * math.cos(math.radians(-60)))
    env.set_agent_state(AgentState(np.array([x, y]), -math.pi / 2))  # straight into the wall: no slide
    _, _, _, _, info = env.step(1)
    assert info["collided"] and np.allclose(env.agent_state.position, (x, y))


def _rollout(env: HousesEnv, seed: int, actions) -> np.ndarray:
    env.reset(seed=seed)
    for a in actions:
        env.step(a)
    return env.trajectory


def test_noise_off_and_on(make_env):
    actions = [1, 1, 2, 1, 1, 3, 1, 1]
    clean = make_env()
    traj = _rollout(clean, 5, actions)
    steps = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    assert np.all(steps <= 0.25 + 1e-9) and np.any(np.isclose(steps, 0.25))  # exact steps (or slides)
    noisy = make_env(forward_noise=0.05, turn_noise=3.0)
    a, b = _rollout(noisy, 5, actions), _rollout(noisy, 5, actions)
    assert np.array_equal(a, b)  # seeded per (seed, episode)
    assert not np.allclose(a, traj)
    moved = np.linalg.norm(np.diff(a, axis=0), axis=1)
    assert np.any((moved > 0) & (np.abs(moved - 0.25) > 1e-6))


def test_noise_does_not_depend_on_what_ran_before(make_env):
    """A noisy episode's trajectory is the same whichever worker or slot runs it, after whatever."""
    env = make_env(forward_noise=0.05, turn_noise=3.0)
    env.reset(seed=1)
    first = env.episode
    env.reset(seed=2)
    second = env.episode

    def walk(episode):
        env.reset(options={"episode": episode})
        for a in [1, 2, 1, 1, 3, 1]:
            env.step(a)
        return env.trajectory.copy()

    alone = walk(second)
    walk(first)
    assert np.array_equal(walk(second), alone)


def test_start_in_a_wall_names_episode_and_field(env):
    sem = env.load_scene("unseen_000")
    x0, y0, x1, y1 = sem.rooms[0].bounds
    wall = (x0, (y0 + y1) / 2)
    ep = Episode("12", 0, "unseen_000", geometry.xy_to_position(wall), geometry.heading_to_quaternion(0.0),
                 [Goal(geometry.xy_to_position(env.sample_navigable_point(np.random.default_rng(0))))],
                 [geometry.xy_to_position(wall)], Instruction("go"))
    with pytest.raises(EpisodeError, match=r"episode 12: field 'start_position' .* is not navigable in scene unseen_000"):
        env.reset(options={"episode": ep})


def test_unknown_scene_is_a_clear_error(env):
    with pytest.raises(ValueError, match="unknown scene 'train_099'"):
        env.load_scene("train_099")


def test_async_vector_env_two_workers():
    factory = functools.partial(HousesEnv, resolution=32, num_train_scenes=2, num_val_unseen_scenes=0)
    vec = gym.vector.AsyncVectorEnv([factory, factory])
    try:
        obs, _ = vec.reset(seed=0)
        assert obs["rgb"].shape == (2, 32, 32, 3)
        for _ in range(10):
            obs, _, _, _, info = vec.step(np.array([1, 2]))
        assert obs["depth"].shape == (2, 32, 32, 1)
        assert list(obs["step"]) == [10, 10]
    finally:
        vec.close()
