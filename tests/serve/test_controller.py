"""Chunk → relative pose → smooth, limited motion; the houses simulator's continuous motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decovln.core.actions import Action
from decovln.core.types import AgentState
from decovln.serve.controller import Limits, UnicycleController, compose, integrate, plan, relative
from decovln.plugins.simulators.houses.env import HousesEnv
from decovln.plugins.simulators.houses.navgrid import NavGrid

F, L, R, S = Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.STOP
DT = 0.05


def test_the_papers_chunk_is_one_relative_pose():
    assert plan([F, F, L, S], "pose", 0.25, 15.0) == [pytest.approx((0.5, 0.0, math.radians(15)))]
    assert plan([F, F, L, S], "actions", 0.25, 15.0) == [pytest.approx(p) for p in
                                                         [(0.25, 0, 0), (0.25, 0, 0), (0, 0, math.radians(15))]]
    assert plan([S, F], "pose", 0.25, 15.0) == []
    with pytest.raises(ValueError, match="robot.execution"):
        plan([F], "teleport", 0.25, 15.0)
    pose = (1.0, 2.0, math.pi / 2)
    assert relative(pose, compose(pose, (0.5, -0.2, 0.3))) == pytest.approx((0.5, -0.2, 0.3))


@pytest.mark.parametrize("chunk", [[F, F, L, S], [F, F, F, F], [L, L, F, F], [R, F, L, F], [R, R, R, R], [F]])
def test_a_chunk_ends_within_tolerance_of_its_pose_with_bounded_accelerations(chunk):
    limits = Limits()
    (delta,) = plan(chunk, "pose", 0.25, 15.0)
    pose = (0.3, -0.4, 0.7)
    target = compose(pose, delta)
    controller = UnicycleController(limits)
    controller.set_target(target, pose)
    commands = [(0.0, 0.0)]
    for _ in range(int(10 / DT)):
        commands.append(controller.update(pose, DT))
        pose = integrate(pose, *commands[-1], DT)
        if controller.target is None and not controller.moving:
            break
    assert controller.target is None and controller.stalled == 0
    ex, ey, eh = relative(target, pose)
    assert math.hypot(ex, ey) <= 2 * limits.position_tolerance and abs(eh) <= 2 * limits.heading_tolerance
    v, w = np.array(commands).T
    assert np.abs(np.diff(v) / DT).max() <= limits.max_linear_accel + 1e-9
    assert np.abs(np.diff(w) / DT).max() <= limits.max_angular_accel + 1e-9
    assert v.min() >= 0 and v.max() <= limits.max_linear + 1e-9 and np.abs(w).max() <= limits.max_angular + 1e-9


def test_clearing_the_target_brakes_within_the_limits():
    limits = Limits()
    controller = UnicycleController(limits)
    pose = (0.0, 0.0, 0.0)
    controller.set_target((3.0, 0.0, 0.0), pose)
    for _ in range(40):
        pose = integrate(pose, *controller.update(pose, DT), DT)
    assert controller.v == pytest.approx(limits.max_linear)
    controller.clear()
    speeds = [controller.update(pose, DT)[0] for _ in range(20)]
    assert speeds[-1] == 0.0 and all(a - b <= limits.max_linear_accel * DT + 1e-9 for a, b in zip(speeds, speeds[1:]))


def test_a_target_the_base_rolled_past_is_reached_without_turning_round():
    """A chunk composed on an older frame's pose while the base was still rolling: its pure turn lies a
    few centimetres behind the base, which turns in place there instead of turning round to drive back."""
    limits = Limits()
    controller = UnicycleController(limits)
    pose = (0.0, 0.0, 0.0)
    controller.set_target((3.0, 0.0, 0.0), pose)
    for _ in range(40):  # full speed
        pose = integrate(pose, *controller.update(pose, DT), DT)
    target = compose((pose[0] - 0.05, pose[1], pose[2]), (0.0, 0.0, math.radians(-15)))  # frame 5 cm back
    controller.set_target(target, pose)
    headings = []
    for _ in range(int(3 / DT)):
        pose = integrate(pose, *controller.update(pose, DT), DT)
        headings.append(pose[2])
        if controller.target is None and not controller.moving:
            break
    assert controller.target is None and controller.stalled == 0
    assert abs(relative(target, pose)[2]) <= 2 * limits.heading_tolerance
    assert max(headings) <= limits.heading_tolerance  # never turned the other way (round, towards the target)
    assert min(headings) >= math.radians(-15) - 2 * limits.heading_tolerance
    assert math.hypot(*relative(pose, target)[:2]) <= 2 * controller.overshoot  # it only braked past it


def _env_on(blocked: np.ndarray) -> HousesEnv:
    """The houses simulator on a synthetic 5 cm grid (``blocked`` before inflation by the agent radius)."""
    env = HousesEnv(resolution=16, num_train_scenes=1, num_val_unseen_scenes=0, render_observations=False)
    env.reset(seed=0, options={"scene_id": "train_000"})
    grid = NavGrid(blocked, (0.0, 0.0), 0.05, env.agent_radius)
    env._grids[env.episode.scene_id] = grid
    env._goal_field = np.zeros(grid.shape)
    return env


def _diagonal_wall() -> np.ndarray:
    i, j = np.mgrid[:120, :120]
    return (i > j + 20) | (i < 2) | (i > 117) | (j < 2) | (j > 117)  # above the line y = x + 1 m: a staircase


def _box() -> np.ndarray:
    i, j = np.mgrid[:120, :120]
    box = (i <= 20) & (j >= 50) & (j <= 80)  # its top-left corner at (2.5, 1)
    return box | (i < 2) | (i > 117) | (j < 2) | (j > 117)


@pytest.mark.parametrize(("blocked", "start", "heading", "along"), [
    (_diagonal_wall, (1.5, None), 90.0, 45.0),  # pressed into a 45 degree staircase, 45 degrees off it
    (_diagonal_wall, (1.5, None), 60.0, 45.0),  # ... and 15 degrees off it
    (_box, (2.0, 1.16), 0.0, 0.0),  # grazing a box's inflated (rounded, cell-stepped) corner 2 cm below its top
    (_box, (2.0, 1.10), 0.0, 0.0),  # ... 8 cm below
])
def test_continuous_motion_slides_along_staircase_outlines(blocked, start, heading, along):
    env = _env_on(blocked())
    try:
        grid = env.grid
        x, y = start
        if y is None:  # pressed against the wall: the last free point on the way up from y = 2.2 m
            y = 2.2
            while grid.is_free((x, y + 0.005)):
                y += 0.005
        env.set_agent_state(AgentState(np.array([x, y]), math.radians(heading)))
        step = Limits().max_linear * DT
        positions = [env.agent_state.position]
        for _ in range(80):
            env.move_continuous(step, 0.0)
            positions.append(env.agent_state.position)
            assert grid.is_free(positions[-1])
        assert np.linalg.norm(np.diff(positions, axis=0), axis=1).max() <= step + 1e-9  # never faster than told
        direction = np.array([math.cos(math.radians(along)), math.sin(math.radians(along))])
        progress = float((env.agent_state.position - np.array([x, y])) @ direction)
        # slid along the obstacle at no less than half the commanded speed's share along it
        assert progress >= 0.5 * 80 * step * math.cos(math.radians(heading - along))
    finally:
        env.close()


def test_continuous_motion_in_the_houses_slides_along_walls_and_never_passes_them():
    env = HousesEnv(resolution=16, num_train_scenes=1, num_val_unseen_scenes=0)
    try:
        env.reset(seed=0, options={"scene_id": "train_000"})  # a fixed episode
        start = env.agent_state
        obs, info = env.move_continuous(0.02, 0.1, observe=True)
        assert obs["rgb"].shape == (16, 16, 3) and env.agent_state.heading == pytest.approx(start.heading + 0.1)
        moved = np.linalg.norm(env.agent_state.position - start.position)
        assert moved == pytest.approx(0.02) or info["collided"]
        collided = False
        for _ in range(400):  # straight on for 8 m: it meets a wall
            _, info = env.move_continuous(0.02, 0.0)
            collided |= info["collided"]
            assert env.is_navigable(env.agent_state.position)
        assert collided and env.move_continuous(0.0, 0.0)[0] is None
        assert len(env.trajectory) == 403
    finally:
        env.close()
