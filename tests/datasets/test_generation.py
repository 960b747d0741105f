"""Episode generation on real `houses` scenes: determinism, ranges, reverse, long horizon, the stage."""

import numpy as np
import pytest
from omegaconf import OmegaConf

from decovln.core.geometry import position_to_xy
from decovln.core.interfaces import DATASETS, EXPERTS, SIMULATORS
from decovln.core.metrics import path_length
from decovln.pipeline.graph.episodes import (
    build_simulator,
    dataset_options,
    expert_ground_truth,
    load_episodes,
    load_ground_truth,
    parallel_ground_truth,
    split_statistics,
)
from decovln.plugins.datasets.instructions import count_words
from decovln.run import run_task
from tests.conftest import CONF_DIR, compose_config


@pytest.fixture(scope="module")
def sim():
    simulator = SIMULATORS.build({"name": "houses", "seed": 0, "num_train_scenes": 2, "num_val_unseen_scenes": 1,
                                  "min_rooms": 6, "resolution": 16})
    yield simulator
    simulator.close()


def xy_path(ep):
    return np.array([position_to_xy(p) for p in ep.reference_path])


@pytest.mark.parametrize("name, lengths, words", [("r2r_style", (7, 15), (25, 40)), ("rxr_style", (10, 20), (60, 120))])
def test_generated_episodes(sim, name, lengths, words):
    counts = {"train": 6, "val_seen": 4, "val_unseen": 4}
    ds = DATASETS.build({"name": name, "seed": 3, "num_episodes": counts})
    splits = {s: ds.episodes(s, sim) for s in counts}
    again = DATASETS.build({"name": name, "seed": 3, "num_episodes": counts}).episodes("train", sim)
    assert [e.to_dict() for e in again] == [e.to_dict() for e in splits["train"]]
    other_seed = DATASETS.build({"name": name, "seed": 4, "num_episodes": counts}).episodes("train", sim)
    assert [e.start_position for e in other_seed] != [e.start_position for e in splits["train"]]
    ids = [e.episode_id for eps in splits.values() for e in eps]
    assert len(set(ids)) == len(ids) == sum(counts.values())
    assert {e.scene_id for e in splits["val_seen"]} <= set(sim.scene_ids("train"))
    assert {e.scene_id for e in splits["val_unseen"]} == set(sim.scene_ids("val_unseen"))
    train_pairs = {(tuple(e.start_position), tuple(e.goal_position)) for e in splits["train"]}
    assert not train_pairs & {(tuple(e.start_position), tuple(e.goal_position)) for e in splits["val_seen"]}
    in_range = 0
    for ep in ids and [e for eps in splits.values() for e in eps]:
        assert lengths[0] <= ep.info["geodesic_distance"] <= lengths[1]
        sim.load_scene(ep.scene_id)
        start, goal = position_to_xy(ep.start_position), position_to_xy(ep.goal_position)
        assert sim.is_navigable(start) and sim.is_navigable(goal)
        assert sim.geodesic_distance(start, goal) == pytest.approx(ep.info["geodesic_distance"], rel=0.02)
        assert path_length(xy_path(ep)) >= ep.info["geodesic_distance"] * 0.95
        assert np.max(np.linalg.norm(np.diff(xy_path(ep), axis=0), axis=1)) <= 2.0 + 1e-9
        in_range += words[0] <= count_words(ep.instruction.instruction_text) <= words[1]
    assert in_range >= 0.85 * len(ids)


def test_reverse_episodes(sim):
    ds = DATASETS.build({"name": "r2r_style", "seed": 0, "num_episodes": {"train": 4, "val_unseen": 2}, "reverse": True})
    train = ds.episodes("train", sim)
    forward = {e.episode_id: e for e in train if "reverse_of" not in e.info}
    backward = [e for e in train if "reverse_of" in e.info]
    assert len(forward) == len(backward) == 4
    for rev in backward:
        orig = forward[rev.info["reverse_of"]]
        assert rev.episode_id == orig.episode_id + "_rev" and rev.scene_id == orig.scene_id
        np.testing.assert_allclose(xy_path(rev)[[0, -1]], xy_path(orig)[[-1, 0]], atol=1e-9)
        assert rev.instruction.instruction_text != orig.instruction.instruction_text
    assert all("reverse_of" not in e.info for e in ds.episodes("val_unseen", sim))  # augmentation: train only


def test_long_horizon_stitching(sim):
    ds = DATASETS.build({"name": "long_horizon", "seed": 0, "base": {"name": "r2r_style", "seed": 0},
                         "num_episodes": {"val_unseen": 2, "long_horizon": 4}, "join_radius": 2.0, "pool_size": 60})
    assert len(ds.episodes("val_unseen", sim)) == 2
    eps = ds.episodes("long_horizon", sim)
    assert len(eps) == 4 and ds.stats["episodes"] == 4
    assert ds.stats["mean_path_length_m"] > 18.0
    stitched = [e for e in eps if e.info["long_horizon"] == "stitched"]
    assert stitched, "a pool of 60 episodes in one scene should give pairs joined within 2 m"
    sources = [s for e in eps for s in e.info["sources"]]
    assert len(sources) == len(set(sources))  # each pool episode used once
    for ep in eps:
        assert path_length(xy_path(ep)) > 18.0
    pool = {e.episode_id: e for e in ds.pool.episodes("val_unseen", sim)}
    for e in stitched:  # goal_clearance (3 m): stopping anywhere on the first path never succeeds
        sim.load_scene(e.scene_id)
        goal = position_to_xy(e.goal_position)
        first = pool[e.info["sources"][0]]
        assert min(sim.geodesic_distance(position_to_xy(p), goal) for p in first.reference_path) > 3.0
    ep = stitched[0]
    assert count_words(ep.instruction.instruction_text) > 40
    assert ep.info["geodesic_distance"] == pytest.approx(
        sim.geodesic_distance(position_to_xy(ep.start_position), position_to_xy(ep.goal_position)), rel=0.02)


def test_long_horizon_goal_clearance_holds_in_every_scene():
    """The clearance is a geodesic on the pair's own scene, not on whichever scene was loaded last."""
    sim = SIMULATORS.build({"name": "houses", "seed": 0, "num_train_scenes": 2, "num_val_unseen_scenes": 3,
                            "min_rooms": 6, "resolution": 16})
    ds = DATASETS.build({"name": "long_horizon", "seed": 0, "base": {"name": "r2r_style", "seed": 0},
                         "num_episodes": {"val_unseen": 2, "long_horizon": 60}, "join_radius": 2.0, "pool_size": 150})
    eps = ds.episodes("long_horizon", sim)
    pool = {e.episode_id: e for e in ds.pool.episodes("val_unseen", sim)}
    stitched = [e for e in eps if e.info["long_horizon"] == "stitched"]
    assert len({e.scene_id for e in stitched}) == 3
    for e in stitched:
        sim.load_scene(e.scene_id)
        goal = position_to_xy(e.goal_position)
        first = pool[e.info["sources"][0]]
        assert min(sim.geodesic_distance(position_to_xy(p), goal) for p in first.reference_path) > 3.0
    sim.close()


def test_the_long_horizon_expert_walks_every_stitched_reference_in_order():
    """With the experiment's expert options it walks each stitched path within 5 % of its length and
    reaches every goal; the nearest-segment follower shortcuts paths that double back."""
    sim = SIMULATORS.build({"name": "houses", "seed": 0, "num_train_scenes": 2, "num_val_unseen_scenes": 3,
                            "min_rooms": 6, "resolution": 16})
    ds = DATASETS.build({"name": "long_horizon", "seed": 0, "base": {"name": "r2r_style", "seed": 0},
                         "num_episodes": {"val_unseen": 2, "long_horizon": 24}, "join_radius": 2.0, "pool_size": 100})
    eps = ds.episodes("long_horizon", sim)
    options = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "experiment" / "long_horizon.yaml").expert)

    def ratios(expert_options: dict) -> tuple[np.ndarray, list[float]]:
        gt = expert_ground_truth(sim, EXPERTS.build({"name": "shortest_path", **expert_options}), eps)
        walked = [np.array([position_to_xy(p) for p in gt[e.episode_id]["locations"]]) for e in eps]
        ratio = np.array([path_length(w) / path_length(xy_path(e)) for w, e in zip(walked, eps)])
        goal_gaps = []
        for w, e in zip(walked, eps):
            sim.load_scene(e.scene_id)
            goal_gaps.append(sim.geodesic_distance(w[-1], position_to_xy(e.goal_position)))
        return ratio, goal_gaps

    ratio, goal_gaps = ratios(options)
    assert len(eps) >= 20 and np.abs(ratio - 1).max() <= 0.05, np.round(ratio, 3)
    assert max(goal_gaps) <= eps[0].goals[0].radius  # SR 100
    nearest, _ = ratios({})
    assert (nearest < 0.8).sum() >= len(eps) // 4  # what the heading fixes: shortcuts onto the way back
    sim.close()


def test_generate_stage_writes_cache_and_skips_when_cached(make_cfg, tmp_path, capsys):
    cfg = make_cfg("task=generate", "simulator.num_train_scenes=2", "simulator.num_val_unseen_scenes=1",
                   "dataset.num_episodes.train=3", "dataset.num_episodes.val_seen=2", "dataset.num_episodes.val_unseen=2")
    if "shortest_path" not in EXPERTS.names():
        pytest.skip("the shortest_path expert is not registered yet (needed for the _gt files)")
    first = run_task(cfg, tmp_path / "run")
    assert not first["cached"] and first["splits"]["train"]["episodes"] == 3
    assert "Episodes (r2r_style)" in capsys.readouterr().out
    assert run_task(cfg, tmp_path / "run2")["cached"]
    episodes = load_episodes(cfg, "val_unseen", cfg.paths.cache)
    gt = load_ground_truth(cfg, "val_unseen", cfg.paths.cache)
    assert set(gt) == {e.episode_id for e in episodes}
    for ep in episodes:
        assert ep.instruction.instruction_tokens and all(t > 1 for t in ep.instruction.instruction_tokens)
        locations = np.array([position_to_xy(p) for p in gt[ep.episode_id]["locations"]])
        assert np.allclose(locations[0], position_to_xy(ep.start_position))
        assert np.linalg.norm(locations[-1] - position_to_xy(ep.goal_position)) < 3.0
        assert gt[ep.episode_id]["actions"][-1] == 0
    assert split_statistics(episodes)["episodes"] == 2
    with pytest.raises(ValueError, match="split 'test' is not generated by dataset 'r2r_style'"):
        load_episodes(cfg, "test", cfg.paths.cache)


def test_episodes_that_cannot_be_scored_are_rejected_by_name(sim):
    import dataclasses

    from decovln.core.episode_io import validate_split
    from decovln.core.types import EpisodeError, Goal, Instruction

    good = DATASETS.build({"name": "r2r_style", "seed": 3, "num_episodes": {"train": 3}}).episodes("train", sim)
    validate_split(sim, "train", good, "test")
    e = good[0]
    x, y, z = e.goal_position
    bad = {
        "instruction.instruction_text": dataclasses.replace(e, instruction=Instruction("  ")),
        "goals\\[0\\].position' .* lies outside": dataclasses.replace(e, goals=[Goal([x + 500.0, y, z])]),
        "start_position": dataclasses.replace(e, start_position=[x + 500.0, y, z]),
        "scene_id": dataclasses.replace(e, scene_id="train_999x"),
    }
    for field, episode in bad.items():
        with pytest.raises(EpisodeError, match=f"test: split train: episode {e.episode_id}: field '{field}"):
            validate_split(sim, "train", [*good[1:], episode], "test")
    with pytest.raises(EpisodeError, match="split val_unseen has no episodes"):
        validate_split(sim, "val_unseen", [], "test")


def test_a_goal_outside_the_house_is_rejected_or_skipped_with_a_count(sim, caplog):
    """Inside the map's margin but in no room: it used to be snapped to the nearest navigable cell."""
    import dataclasses

    from decovln.core.episode_io import validate_split
    from decovln.core.types import EpisodeError, Goal

    good = DATASETS.build({"name": "r2r_style", "seed": 3, "num_episodes": {"train": 3}}).episodes("train", sim)
    sim.load_scene(good[0].scene_id)
    x0, y0, _, _ = sim.navigation_map()[1]
    height = good[0].goal_position[1]
    outside = dataclasses.replace(good[0], goals=[Goal([x0 + 0.2, height, -(y0 + 0.2)])])
    with pytest.raises(EpisodeError, match=rf"episode {good[0].episode_id}: field 'goals\[0\].position' .* no room"):
        validate_split(sim, "train", [outside, *good[1:]], "test")
    kept = validate_split(sim, "train", [outside, *good[1:]], "test", invalid="skip")
    assert kept == good[1:]
    assert "skipped 1 of 3 invalid episodes" in caplog.text and good[0].episode_id in caplog.text
    with pytest.raises(EpisodeError, match="every one of its 1 episodes is invalid"):
        validate_split(sim, "train", [outside], "test", invalid="skip")


def test_ground_truth_over_two_workers_is_the_in_process_one():
    cfg = compose_config(["scale=smoke"])
    sim = build_simulator(cfg)
    episodes = DATASETS.build(dataset_options(cfg)).episodes("val_unseen", sim)[:12]
    expected = expert_ground_truth(sim, EXPERTS.build(cfg.expert), episodes)
    sim.close()
    assert len(expected) == len(episodes) >= 4 and parallel_ground_truth(cfg, episodes, num_workers=2) == expected
