"""Held-out input ablation of a trained policy: frames blanked, instructions swapped."""

from __future__ import annotations

import pytest
import torch

from decovln.core.input_edits import swap_sample_instructions
from decovln.core.types import TrainingSample
from decovln.pipeline.training.held_out_ablation import VARIANTS, input_ablation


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
    swapped = swap_sample_instructions(samples)
    for before, after in zip(samples, swapped):
        assert after.instruction != before.instruction and after.target == before.target


def test_no_action_samples_is_an_error(tiny_vlm, samples):
    qa = [TrainingSample("what colour is the sofa?", s.memory_rgb, s.recent_rgb, [], answer="red") for s in samples]
    with pytest.raises(ValueError, match="no action samples"):
        input_ablation(tiny_vlm(), qa)


def test_validation_holds_out_whole_houses():
    from decovln.pipeline.graph.sft import split_by_scene

    class Samples:  # the two attributes split_by_scene reads, as ChunkSamples has them
        scenes = [f"train_{i % 10:03d}" for i in range(40)]
        index = [type("Item", (), {"episode": e})() for e in range(40) for _ in range(3)]

    train, val = split_by_scene(Samples(), 0.2)
    held = {Samples.scenes[Samples.index[i].episode] for i in val.indices}
    seen = {Samples.scenes[Samples.index[i].episode] for i in train.indices}
    assert len(held) == 2 and not held & seen and len(train) + len(val) == 120
