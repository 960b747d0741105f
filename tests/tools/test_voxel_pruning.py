"""decovln/tools/voxel_pruning.py: the share of memory tokens voxel pruning drops, at the patch grid and pooled."""

from __future__ import annotations

from importlib import import_module

import numpy as np
import pytest


@pytest.fixture(scope="module")
def voxel_pruning():
    return import_module("decovln.tools.voxel_pruning")


def test_a_pooled_token_is_dropped_only_when_all_its_patches_are(voxel_pruning):
    frame = np.ones((4, 4), bool)
    frame[:2, :2] = False  # the top-left pooled cell loses all four of its patches
    frame[2, 3] = False    # the bottom-right cell loses one of four: it stays
    patch, pooled = voxel_pruning.pruned_shares([frame.reshape(1, 16)], pooled_side=2)
    assert patch == pytest.approx(5 / 16)
    assert pooled == pytest.approx(1 / 4)


def test_at_the_pooled_grid_both_shares_agree_and_no_selection_drops_nothing(voxel_pruning):
    mask = np.array([[True, False, True, True], [False, False, True, True]])
    assert voxel_pruning.pruned_shares([mask], pooled_side=2) == pytest.approx((3 / 8, 3 / 8))
    assert voxel_pruning.pruned_shares([], pooled_side=2) == (0.0, 0.0)
