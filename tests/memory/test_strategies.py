"""Memory strategies against plain reference implementations of their definitions, and the paper's limits."""

from __future__ import annotations

import dataclasses

import memory_reference as reference
import numpy as np
import pytest
import torch

from decovln.core.interfaces import MEMORY
from decovln.core.registry import RegistryError
from decovln.core.types import FrameRecord

DIM = 16
WINDOW = 4


def random_episode(n: int, seed: int, res: int = 16):
    rng = np.random.default_rng(seed)
    emb = rng.normal(size=(n, DIM)).astype(np.float32)
    emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    instr = rng.normal(size=DIM).astype(np.float32)
    depth = rng.uniform(0.3, 6.0, size=(n, res, res, 1)).astype(np.float32)
    depth[:, 0, :, 0] = np.where(rng.random((n, res)) < 0.3, 0.0, depth[:, 0, :, 0])  # some invalid depth
    xy = np.cumsum(rng.normal(scale=0.2, size=(n, 2)), axis=0)
    heading = np.cumsum(rng.normal(scale=0.3, size=n))
    poses = [(float(a), float(b), float(h)) for (a, b), h in zip(xy, heading)]
    records = [FrameRecord(t, np.zeros((res, res, 3), np.uint8), depth[t], poses[t], emb[t]) for t in range(n)]
    return records, emb, instr


def run(name: str, records, instr, **options):
    memory = MEMORY.build({"name": name, **options})
    memory.reset(None if instr is None else torch.from_numpy(instr))
    for r in records:
        memory.observe(r)
    return memory, memory.select()


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("lam,w_v", [(0.5, 0.5), (0.8, 0.2), (0.2, 0.9)])
def test_amr_matches_reference(seed: int, lam: float, w_v: float) -> None:
    records, emb, instr = random_episode(40, seed)
    _, sel = run("amr", records, instr, k=8, lambda_r=lam, w_v=w_v)
    pool = list(range(len(records) - WINDOW))
    assert sel.indices == reference.greedy_amr(emb.tolist(), instr.tolist(), pool, 8, lam, w_v, 1e-6)
    assert sel.token_mask is None


@pytest.mark.parametrize("seed", range(3))
def test_amr_bounded_pool_matches_reference(seed: int) -> None:
    records, emb, instr = random_episode(120, seed)
    memory = MEMORY.build({"name": "amr", "k": 6, "pool_size": 20})
    memory.reset(torch.from_numpy(instr))
    for r in records:
        memory.observe(r)
        eligible = r.t + 1 - WINDOW
        if r.t % 13 == 0 and eligible > 0:
            pool = list(range(max(0, eligible - 20), eligible))
            assert memory.select().indices == reference.greedy_amr(emb.tolist(), instr.tolist(), pool, 6, 0.5, 0.5, 1e-6)
    assert memory.bank.emb.shape[0] <= 4 * (20 + WINDOW)  # storage bounded by the pool


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("lam,w_v", [(0.5, 0.5), (0.8, 0.2)])
def test_amr_replay_of_an_episode_is_its_step_by_step_selection(seed: int, lam: float, w_v: float) -> None:
    records, emb, instr = random_episode(300, seed)  # more steps than one replay block
    records[60:75] = [dataclasses.replace(r, embedding=emb[60]) for r in records[60:75]]  # a static view: exact ties
    options = {"name": "amr", "k": 8, "lambda_r": lam, "w_v": w_v}
    memory = MEMORY.build(options)
    memory.reset(torch.from_numpy(instr))
    stepwise = {}
    for r in records:
        memory.observe(r)
        stepwise[r.t] = memory.select().indices
    replayer = MEMORY.build(options)
    replayer.reset(torch.from_numpy(instr))
    assert {t: s.indices for t, s in replayer.replay(records, range(300)).items()} == stepwise  # float for float


@pytest.mark.parametrize("name", ["amr", "uniform"])
def test_replay_of_steps_past_the_frames_is_refused_by_name(name: str) -> None:
    records, _, instr = random_episode(10, 0)
    memory = MEMORY.build({"name": name})
    memory.reset(torch.from_numpy(instr))
    with pytest.raises(ValueError, match=r"steps \[20\] are not frames of the 10 given"):
        memory.replay(records, [5, 20])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("lam,w_v", [(0.5, 0.5), (0.9, 0.3), (0.1, 0.5)])
def test_amr_streaming_matches_reference(seed: int, lam: float, w_v: float) -> None:
    records, emb, instr = random_episode(60, seed)
    memory, sel = run("amr_streaming", records, instr, k=8, lambda_r=lam, w_v=w_v)
    assert sel.indices == reference.streaming_amr(emb.tolist(), instr.tolist(), 60 - WINDOW, 8, lam, w_v, 1e-6)


def test_amr_streaming_storage_does_not_grow() -> None:
    records, _, instr = random_episode(300, 0)
    memory = MEMORY.build({"name": "amr_streaming", "k": 8})
    memory.reset(torch.from_numpy(instr))
    sizes = []
    for r in records:
        memory.observe(r)
        sizes.append(memory.nbytes)
    assert max(sizes[50:]) == sizes[50]


@pytest.mark.parametrize("name", ["amr", "amr_streaming"])
def test_lambda_one_returns_top_k_relevance(name: str) -> None:
    records, emb, instr = random_episode(50, 1)
    _, sel = run(name, records, instr, k=8, lambda_r=1.0)
    rel = emb[: 50 - WINDOW] @ (instr / np.linalg.norm(instr))
    assert sel.indices == sorted(np.argsort(-rel)[:8].tolist())


@pytest.mark.parametrize("w_v,smooth", [(0.0, False), (0.5, True)])
def test_lambda_zero_spreads_like_uniform(w_v: float, smooth: bool) -> None:
    """λ_R → 0 leaves only the redundancy penalty: picks cover the history like uniform sampling.

    With ``smooth`` the embeddings drift like a video (similarity falls with the time gap), so the
    visual term spreads the picks too.
    """
    n, k = 100, 8
    records, emb, instr = random_episode(n, 2)
    if smooth:
        walk = np.cumsum(np.random.default_rng(3).normal(size=(n, DIM)), axis=0)
        for r, e in zip(records, walk / np.linalg.norm(walk, axis=1, keepdims=True)):
            r.embedding = e.astype(np.float32)
    _, sel = run("amr", records, instr, k=k, lambda_r=1e-4, w_v=w_v)
    eligible = n - WINDOW
    gaps = np.diff([-1, *sel.indices, eligible])
    uniform_gap = eligible / k
    assert gaps.max() <= 2 * uniform_gap, (sel.indices, gaps)


@pytest.mark.parametrize("n", [0, 3, 5, 9, 12, 57])
@pytest.mark.parametrize("k", [1, 3, 8])
def test_uniform_and_recent_definitions(n: int, k: int) -> None:
    records, _, _ = random_episode(n, 0) if n else ([], None, None)
    eligible = max(0, n - WINDOW)
    _, sel = run("uniform", records, None, k=k)
    assert sel.indices == reference.uniform(eligible, k)
    _, sel = run("recent", records, None, k=k)
    assert sel.indices == list(range(max(0, eligible - k), eligible))


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("voxel_size", [0.25, 1.0])
def test_voxel_matches_reference(seed: int, voxel_size: float) -> None:
    records, _, _ = random_episode(45, seed)
    memory, sel = run("voxel", records, None, k=8, voxel_size=voxel_size, patch_grid=4)
    assert memory.requires_depth
    assert sel.indices == reference.uniform(45 - WINDOW, 8)
    depths = [r.depth[..., 0].tolist() for r in records]
    expected = reference.voxel_mask(depths, [r.pose for r in records], sel.indices, 4, 90.0, 1.25, voxel_size, 10.0)
    assert sel.token_mask.dtype == bool and sel.token_mask.shape == (8, 16)
    assert sel.token_mask.tolist() == expected


def test_voxel_prunes_a_static_view_to_the_newest_frame() -> None:
    """An agent standing still sees the same voxels: only the newest sampled frame keeps tokens."""
    depth = np.full((16, 16, 1), 2.0, np.float32)
    records = [FrameRecord(t, np.zeros((16, 16, 3), np.uint8), depth, (1.0, 2.0, 0.3)) for t in range(20)]
    _, sel = run("voxel", records, None, k=4)
    assert sel.token_mask.shape == (4, 64)
    assert not sel.token_mask[:-1].any() and sel.token_mask[-1].all()


@pytest.mark.parametrize("name", ["uniform", "recent", "voxel", "amr", "amr_streaming"])
@pytest.mark.parametrize("n", [2, 7, 30])
def test_selection_invariants(name: str, n: int) -> None:
    records, _, instr = random_episode(n, 5)
    _, sel = run(name, records, instr, k=8)
    eligible = max(0, n - WINDOW)
    assert sel.indices == sorted(set(sel.indices))  # time order, no duplicates
    assert all(0 <= i < eligible for i in sel.indices)  # never the recent window
    if eligible <= 8:
        assert sel.indices == list(range(eligible))  # K larger than the history: all of it
    else:
        assert len(sel.indices) == 8


def test_recent_window_option_and_reset() -> None:
    records, _, instr = random_episode(10, 0)
    memory, sel = run("recent", records, instr, k=20, recent_window=0)
    assert sel.indices == list(range(10))
    memory.reset(None)
    memory.observe(records[0])
    assert memory.select().indices == [0]


def test_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="lambda_r"):
        MEMORY.build({"name": "amr", "lambda_r": 1.5})
    with pytest.raises(ValueError, match="'k'"):
        MEMORY.build({"name": "uniform", "k": 0})
    with pytest.raises(RegistryError, match="valid options"):
        MEMORY.build({"name": "recent", "lambda_r": 0.5})
    records, _, _ = random_episode(3, 0)
    memory = MEMORY.build({"name": "amr"})
    memory.reset(None)
    with pytest.raises(ValueError, match="expected frame t=0"):
        memory.observe(records[1])
    with pytest.raises(ValueError, match="embedding"):
        memory.observe(FrameRecord(0, records[0].rgb))
    voxel = MEMORY.build({"name": "voxel"})
    voxel.reset(None)
    with pytest.raises(ValueError, match="depth"):
        voxel.observe(FrameRecord(0, records[0].rgb))


def test_backprojection_convention() -> None:
    """Facing +y from (1, 2): the centre token lies ahead at depth, right-hand tokens at larger x."""
    from decovln.plugins.memory.voxel import backproject_patches

    depth = np.full((64, 64), 3.0, np.float32)
    points = backproject_patches(depth, (1.0, 2.0, np.pi / 2), 8, 90.0, 1.25).reshape(8, 8, 3)
    centre = points[3:5, 3:5].reshape(-1, 3).mean(axis=0)
    assert np.allclose(centre, [1.0, 5.0, 1.25], atol=0.05)
    assert points[4, 7, 0] > 1.0 + 2.0 and points[4, 0, 0] < 1.0 - 2.0  # hfov 90: edge at ±depth
    assert points[0, 4, 2] > 1.25 + 2.0  # top row is up


def test_a_recent_window_other_than_the_loops_is_refused_by_name() -> None:
    from decovln.core.interfaces import RECENT_FRAMES
    from decovln.pipeline.builders import memory_factory

    for name in ("uniform", "recent", "amr", "amr_streaming", "voxel"):
        assert MEMORY.build({"name": name}).recent_window == RECENT_FRAMES
        memory_factory({"name": name})
        with pytest.raises(ValueError, match=f"memory.recent_window=6: .* set memory.recent_window={RECENT_FRAMES}"):
            memory_factory({"name": name, "recent_window": 6})
