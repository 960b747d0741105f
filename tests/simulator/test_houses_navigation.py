"""Navigation grid: fast-marching geodesics against closed forms, unreachable cells, paths."""

from __future__ import annotations

import math

import numpy as np

from decovln.plugins.simulators.houses.env import HousesEnv
from decovln.plugins.simulators.houses.navgrid import NavGrid, rasterize

RES, RADIUS = 0.05, 0.18


def test_open_space_matches_euclidean():
    grid = NavGrid(*rasterize([], (0, 0, 10, 10), RES), RES, RADIUS)
    goal = np.array([5.0, 5.0])
    field = grid.goal_field(goal)
    for p in [(1.0, 1.0), (9.0, 5.0), (5.0, 8.3), (2.2, 7.9), (8.6, 1.7)]:
        euclid = float(np.linalg.norm(np.array(p) - goal))
        assert abs(grid.lookup(field, p) - euclid) / euclid < 0.01


def test_around_a_wall_matches_hand_computed_value():
    """Wall x in [4.95, 5.05], y in [0, 7]; from (3, 3) to (7, 3) around its inflated top.

    The inflated wall end is two quarter circles of radius r around (4.95, 7) and (5.05, 7): the
    path is a tangent, an arc, the 0.1 m flat top, an arc and a tangent.
    """
    grid = NavGrid(*rasterize([(4.95, 0.0, 5.05, 7.0)], (0, 0, 10, 10), RES), RES, RADIUS)
    a, c, r = np.array([3.0, 3.0]), np.array([4.95, 7.0]), RADIUS
    dist = float(np.linalg.norm(c - a))
    tangent = math.sqrt(dist**2 - r**2)
    # Angle (at c) of the tangent point, measured from +x; the arc runs from there up to +y.
    towards_a = math.atan2(*(a - c)[::-1])
    t_angle = towards_a - math.acos(r / dist) + 2 * math.pi
    arc = (t_angle - math.pi / 2) * r
    hand = 2 * (tangent + arc) + 0.1
    got = grid.lookup(grid.goal_field((3.0, 3.0)), (7.0, 3.0))
    assert 9.3 < hand < 9.5
    assert abs(got - hand) / hand < 0.02, (got, hand)
    assert got > float(np.linalg.norm(np.array([7.0, 3.0]) - a))


def test_unreachable_is_inf_never_nan():
    grid = NavGrid(*rasterize([(4.95, 0.0, 5.05, 10.0)], (0, 0, 10, 10), RES), RES, RADIUS)
    left, right = (2.0, 5.0), (8.0, 5.0)
    d = grid.lookup(grid.goal_field(left), right)
    assert grid.is_navigable(left) != grid.is_navigable(right)  # only the larger half is navigable
    assert math.isinf(d)
    assert math.isinf(grid.lookup(grid.goal_field(left), (50.0, 50.0)))  # outside the grid
    field = grid.goal_field(left)
    assert not np.isnan(field).any()
    assert len(grid.shortest_path(left, right)) == 0
    assert math.isinf(grid.lookup(grid.goal_field(right), left))


def test_shortest_path_is_taut_and_navigable():
    grid = NavGrid(*rasterize([(4.95, 0.0, 5.05, 7.0)], (0, 0, 10, 10), RES), RES, RADIUS)
    path = grid.shortest_path((3.0, 3.0), (7.0, 3.0))
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() <= 0.5 + 1e-9
    assert all(grid.is_navigable(p) for p in path)
    assert np.allclose(path[0], (3.0, 3.0)) and np.allclose(path[-1], (7.0, 3.0))
    geodesic = grid.lookup(grid.goal_field((7.0, 3.0)), (3.0, 3.0))
    assert abs(steps.sum() - geodesic) / geodesic < 0.03


def test_distance_to_path_and_cache():
    grid = NavGrid(*rasterize([], (0, 0, 10, 10), RES), RES, RADIUS)
    path = np.array([[1.0, 5.0], [5.0, 5.0], [5.0, 9.0]])
    field = grid.path_field(path)
    builds = grid.field_builds
    assert grid.lookup(field, (3.0, 5.0)) < 0.03
    assert abs(grid.lookup(field, (3.0, 3.0)) - 2.0) < 0.02
    assert abs(grid.lookup(field, (7.0, 7.0)) - 2.0) < 0.02
    grid.path_field(path.copy())
    grid.goal_field((5.0, 5.0))
    grid.goal_field((5.0, 5.0))
    assert grid.field_builds == builds + 1  # the path field was cached, the goal field built once


def test_goal_in_obstacle_is_snapped(env):
    env.load_scene("train_000")
    sem = env.semantics()
    obj = sem.objects[0]
    d = env.geodesic_distance(env.sample_navigable_point(np.random.default_rng(0)), obj.position)
    assert math.isfinite(d)


def test_a_scenes_geodesic_fields_are_kept_up_to_field_cache_size():
    sim = HousesEnv(resolution=32, num_train_scenes=1, num_val_unseen_scenes=0, field_cache_size=2)
    try:
        sim.load_scene(sim.scene_ids("train")[0])
        grid = sim.grid
        cells = np.argwhere(grid.navigable)
        goals = [(grid.xs[j], grid.ys[i]) for i, j in cells[:: len(cells) // 3][:3]]
        for goal in goals:  # three goals, one field each: the oldest is dropped
            sim.geodesic_distance(goals[0], goal)
        assert grid.field_builds == 3 and len(grid._fields) == 2
    finally:
        sim.close()
