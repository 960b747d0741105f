"""decovln/tools/dm_reference.py replays a cached trust-region collection: DM measured to the expert's states
against DM to the reference polyline, on a real smoke collection."""

from __future__ import annotations

import json
from importlib import import_module

import numpy as np
import pytest

from decovln.core.atomic import atomic_write_json
from decovln.core.interfaces import CORRECTIONS, SIMULATORS
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph.correction import reference_xy
from decovln.pipeline.graph.episodes import key as episodes_key
from tests.correction.test_correction import make_hook, run, setup  # noqa: F401  (module fixture)

REGION = {"name": "trust_region", "tau": 1.0, "on_path_tolerance": 0.1}


@pytest.fixture(scope="module")
def dm_reference():
    return import_module("decovln.tools.dm_reference")


@pytest.fixture(scope="module")
def collection(setup):  # noqa: F811
    """A trust-region collection of the forward policy, stored where a job's cache keeps one."""
    cfg, ctx, episodes = setup
    root = ctx.cache_dir / "correction" / "replayed"
    run(cfg, make_hook(cfg, CORRECTIONS.build(REGION), root), episodes)
    key = {"policy": {"demos": {"episodes": episodes_key(cfg)}}, "correction": REGION, "collect": {"split": "train"}}
    atomic_write_json(root / "_complete.json", {"key": json.loads(json.dumps(key, default=float)), "files": []})
    return cfg, ctx, episodes, root, key


def test_the_collection_is_found_with_the_ground_truth_of_its_world(collection, dm_reference):
    cfg, ctx, episodes, root, key = collection
    assert dm_reference.collections(ctx.cache_dir) == [(root, key)]
    experts = dm_reference.ground_truth(ctx.cache_dir, key["policy"]["demos"]["episodes"], "train")
    assert set(experts) == {e.episode_id for e in episodes}


def test_dm_to_the_reference_polyline_replays_every_recorded_label(collection, dm_reference):
    """Measured to the path the collection used, no label may change; to the expert's states the
    distances differ (a replay that ignored its input would pass the first check only by luck)."""
    cfg, ctx, episodes, root, key = collection
    simulator = SIMULATORS.build(resolved_dict(cfg.simulator))
    same = dm_reference.compare(root, key, {e.episode_id: reference_xy(e) for e in episodes}, simulator)
    assert same["steps"] > 0 and same["differ"] == 0 and same["gap_max"] < 1e-5  # (poses are stored in float32)
    experts = dm_reference.ground_truth(ctx.cache_dir, key["policy"]["demos"]["episodes"], "train")
    other = dm_reference.compare(root, key, experts, simulator)
    assert other["steps"] == same["steps"] and other["gap_max"] > 0
    assert 0 <= other["differ"] <= 1 and np.isfinite(other["gap_median"])
