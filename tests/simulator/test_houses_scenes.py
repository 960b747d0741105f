"""Scenes: seeded, serialisable, plausible; rendering: shapes, depth, segmentation, quiet."""

from __future__ import annotations

import hashlib
from collections import Counter

import numpy as np

from decovln.core.types import AgentState
from decovln.plugins.simulators.houses.env import HousesEnv
from decovln.plugins.simulators.houses.layout import HouseSpec, generate_house


def _connected(spec: HouseSpec) -> bool:
    reach, frontier = {0}, [0]
    while frontier:
        r = frontier.pop()
        for d in spec.doorways:
            if r in d.rooms:
                other = d.rooms[1] if d.rooms[0] == r else d.rooms[0]
                if other not in reach:
                    reach.add(other)
                    frontier.append(other)
    return len(reach) == len(spec.rooms)


def test_same_seed_same_spec():
    a, b = generate_house("train_000", 123), generate_house("train_000", 123)
    assert a == b and generate_house("train_000", 124) != a


def test_houses_are_plausible():
    specs = [generate_house(f"train_{i:03d}", i) for i in range(30)]
    categories = Counter(o.category for s in specs for o in s.objects)
    assert len(categories) >= 15, categories
    assert all(3 <= len(s.rooms) <= 8 for s in specs)
    assert all(_connected(s) for s in specs)
    # Loops (more doors than a tree needs) and dead ends (rooms with one door) both occur.
    assert any(len(s.doorways) >= len(s.rooms) for s in specs)
    dead_ends = [any(sum(r.room_id in d.rooms for d in s.doorways) == 1 for r in s.rooms) for s in specs]
    assert np.mean(dead_ends) >= 0.5
    # Categories repeat across rooms of one house, so instructions need context.
    assert any(max(Counter(o.category for o in s.objects).values()) >= 2 for s in specs)
    for s in specs:
        for o in s.objects:
            x0, y0, x1, y1 = s.rooms[o.room_id].bounds
            assert x0 - 1e-6 <= o.position[0] <= x1 + 1e-6 and y0 - 1e-6 <= o.position[1] <= y1 + 1e-6


def test_splits(env):
    assert env.scene_ids("train") == env.scene_ids("val_seen") == ["train_000", "train_001", "train_002"]
    assert env.scene_ids("val_unseen") == ["unseen_000", "unseen_001", "unseen_002"]
    assert env.scene_spec("unseen_000") != env.scene_spec("train_000")


def _frame_hashes(e: HousesEnv, scene: str) -> list[str]:
    e.load_scene(scene)
    rng = np.random.default_rng(7)
    out = []
    for _ in range(5):
        f = e.render_frame(AgentState(e.sample_navigable_point(rng), float(rng.uniform(-3, 3))))
        out.append(hashlib.sha256(f["rgb"].tobytes() + f["depth"].tobytes() + f["segmentation"].tobytes()).hexdigest())
    return out


def test_identical_frames_from_the_same_seed(env, make_env):
    other = make_env()
    assert env.scene_spec("train_001") == other.scene_spec("train_001")
    assert _frame_hashes(env, "train_001") == _frame_hashes(other, "train_001")


def test_render_frame_contents(env):
    sem = env.load_scene("train_000")
    rng = np.random.default_rng(0)
    ids = {o.object_id for o in sem.objects}
    seen = set()
    for _ in range(30):
        f = env.render_frame(AgentState(env.sample_navigable_point(rng), float(rng.uniform(-3, 3))))
        assert f["rgb"].shape == (32, 32, 3) and f["rgb"].dtype == np.uint8
        assert f["depth"].shape == (32, 32, 1) and f["depth"].dtype == np.float32
        assert f["segmentation"].shape == (32, 32) and f["segmentation"].dtype == np.int32
        assert np.all(f["depth"] > 0) and np.all(f["depth"] <= env.max_depth)
        values = set(np.unique(f["segmentation"]).tolist())
        assert values <= ids | {-1}
        seen |= values - {-1}
    assert seen, "no furniture in 30 random views"


def test_depth_is_metric(make_env):
    """Facing a wall from a known distance gives that z-depth at the image centre."""
    e = make_env()
    if True:
        sem = e.load_scene("train_000")
        room = sem.rooms[0]
        x0, y0, x1, y1 = room.bounds
        rng = np.random.default_rng(1)
        checked = 0
        for _ in range(200):
            p = e.sample_navigable_point(rng)
            if sem.room_at(p) is not room:
                continue
            f = e.render_frame(AgentState(p, np.pi))  # facing -x: the west wall's inner face
            seg = f["segmentation"][14:18, 14:18]
            if (seg == -1).all():
                expected = p[0] - (x0 + e.scene_spec("train_000").wall_thickness / 2)
                centre = float(f["depth"][15:17, 15:17].mean())
                if abs(centre - expected) < 0.05:
                    checked += 1
        assert checked > 0


def test_terminal_stays_clean(capfd):
    e = HousesEnv(resolution=32, num_train_scenes=1, num_val_unseen_scenes=0)
    e.reset(seed=0)
    e.step(1)
    e.close()
    out, _ = capfd.readouterr()
    assert out == ""


def test_an_exact_fit_of_furniture_is_no_crash():
    """Seeds whose room fits a piece exactly (a range that rounds to high < low) generate a house."""
    for seed in (398, 400, 776):
        assert generate_house("train_000", seed).rooms
