"""Input ablation of a trained policy: frames blanked, instructions swapped."""

from __future__ import annotations

import pytest
import torch

from decovln.core.training.ablation import VARIANTS, _swapped, input_ablation
from decovln.core.types import TrainingSample


def test_variants_score_with_the_policys_own_loss(tiny_vlm, samples):
    policy = tiny_vlm()
    report = input_ablation(policy, samples, batch_size=len(samples))
    assert list(report) == list(VARIANTS)
    with torch.no_grad():
        loss, accuracy = policy.loss(policy.collate(samples))
    assert report["as recorded"]["loss"] == pytest.approx(float(loss), rel=1e-5)
    assert report["as recorded"]["chunk_accuracy"] == pytest.approx(float(accuracy))
    # an untrained model reads its inputs, so each ablation moves the loss
    assert report["frames blanked"]["loss"] != pytest.approx(report["as recorded"]["loss"], rel=1e-4)
    assert report["instructions swapped"]["loss"] != pytest.approx(report["as recorded"]["loss"], rel=1e-4)


def test_swapped_instructions_come_from_other_episodes(samples):
    swapped = _swapped(samples)
    for before, after in zip(samples, swapped):
        assert after.instruction != before.instruction and after.target == before.target


def test_no_action_samples_is_an_error(tiny_vlm, samples):
    qa = [TrainingSample("what colour is the sofa?", s.memory_rgb, s.recent_rgb, [], answer="red") for s in samples]
    with pytest.raises(ValueError, match="no action samples"):
        input_ablation(tiny_vlm(), qa)
