"""A small houses env shared by the simulator tests (32 x 32 frames, few scenes)."""

from __future__ import annotations

import pytest

from decovln.plugins.simulators.houses.env import HousesEnv

SMALL = dict(resolution=32, num_train_scenes=3, num_val_unseen_scenes=3, seed=0)


@pytest.fixture(scope="module")
def env():
    e = HousesEnv(**SMALL)
    yield e
    e.close()


@pytest.fixture
def make_env():
    """``make_env(**overrides)``: a fresh small env, closed after the test."""
    made = []

    def _make(**overrides) -> HousesEnv:
        made.append(HousesEnv(**{**SMALL, **overrides}))
        return made[-1]

    yield _make
    for e in made:
        e.close()
