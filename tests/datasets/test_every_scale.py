"""Every generative dataset generates every split at smoke scale (issue 14 item 9: rxr_style did not),
and every dataset composes at every scale."""

from __future__ import annotations

import pytest

from decovln.core.episode_io import validate_split
from decovln.core.interfaces import DATASETS
from decovln.pipeline.config import SCALES
from decovln.pipeline.graph.episodes import build_simulator, dataset_options, dataset_splits
from tests.conftest import compose_config

GENERATED = ("r2r_style", "rxr_style", "long_horizon")


@pytest.mark.parametrize("dataset", ["rxr_style"])  # r2r_style: every other smoke test; long_horizon: test_generation
def test_every_split_generates_at_smoke_scale(tmp_path, dataset):
    cfg = compose_config(["scale=smoke", "logger=none", f"dataset={dataset}"], runs_dir=tmp_path)
    simulator = build_simulator(cfg)
    try:
        plugin = DATASETS.build(dataset_options(cfg))
        for split in dataset_splits(cfg):
            episodes = validate_split(simulator, split, plugin.episodes(split, simulator), dataset)
            assert len(episodes) == cfg.dataset.num_episodes[split]
    finally:
        simulator.close()


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("dataset", GENERATED)
def test_every_dataset_composes_at_every_scale_with_a_path_range(scale, dataset):
    cfg = compose_config([f"scale={scale}", "logger=none", f"dataset={dataset}"])
    assert dataset_splits(cfg) and DATASETS.get(cfg.dataset.name)
    if "min_length" in cfg.dataset and "max_length" in cfg.dataset:
        assert 0 < cfg.dataset.min_length < cfg.dataset.max_length


def test_val_unseen_does_not_depend_on_the_train_split(tmp_path):
    """scale=medium adds train houses and episodes, and its table pairs with small's by episode:
    the held-out episodes of a seed must not move with the train split's size."""
    def val_unseen(*overrides: str) -> list[dict]:
        cfg = compose_config(["scale=smoke", "logger=none", *overrides], runs_dir=tmp_path)
        simulator = build_simulator(cfg)
        try:
            return [e.to_dict() for e in DATASETS.build(dataset_options(cfg)).episodes("val_unseen", simulator)]
        finally:
            simulator.close()

    base = compose_config(["scale=smoke"], runs_dir=tmp_path)
    more = (f"simulator.num_train_scenes={2 * base.simulator.num_train_scenes}",
            f"dataset.num_episodes.train={2 * base.dataset.num_episodes.train}")
    assert val_unseen() == val_unseen(*more)
