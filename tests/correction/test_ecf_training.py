"""ECF fine-tuning at smoke scale: stored correction pairs + rendered VL QA, mixed, lower the loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import Subset

from decovln.core.interfaces import CORRECTIONS, SIMULATORS
from decovln.pipeline.builders import rollout_parts
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph.correction import (
    CorrectionEpisodes,
    CorrectionHook,
    CorrectionSamples,
    collect_corrections,
)
from decovln.pipeline.graph.demos import cached_frame_features
from decovln.pipeline.graph.ecf import mixture, probe_loss
from decovln.pipeline.graph.vlqa import QASamples, write_qa_set
from decovln.pipeline.parallel import RolloutJob
from decovln.pipeline.training.fit import fit
from decovln.plugins.policies.seq2seq import Seq2SeqPolicy
from decovln.plugins.policies.vlm import VLMPolicy
from tests.correction.test_correction import FORWARD, setup  # noqa: F401  (module fixture)

TINY = dict(image_size=32, patch_size=8, vision_hidden=32, vision_layers=1, vision_heads=2, text_hidden=64,
            text_layers=2, text_heads=2, text_kv_heads=1, tokenizer_vocab_size=400, device="cpu")


def test_vlqa_answers_come_from_the_scene(setup, tmp_path):
    cfg, _, _ = setup
    sim = SIMULATORS.build(resolved_dict(cfg.simulator))
    count = write_qa_set(sim, tmp_path, frames_per_scene=3, seed=0)
    qa = QASamples(tmp_path)
    assert len(qa) == count == 3 * len(sim.scene_ids("train"))
    rooms = {r.room_type for s in sim.scene_ids("train") for r in sim.load_scene(s).rooms} | {"hallway"}
    colours = {o.color for s in sim.scene_ids("train") for o in sim.load_scene(s).objects}
    for sample in (qa[i] for i in range(len(qa))):
        assert sample.answer and not sample.target and sample.recent_rgb.shape[0] == 1
        if sample.instruction == "Which room is this?":
            assert sample.answer in rooms
        elif sample.instruction.startswith("What colour"):
            assert sample.answer in colours


@pytest.mark.slow
def test_ecf_mixture_fine_tuning_lowers_the_loss(setup, tmp_path):
    cfg, _, episodes = setup
    torch.manual_seed(0)
    sim = resolved_dict(cfg.simulator)
    strategy = CORRECTIONS.build({"name": "trust_region", "tau": 3.0})
    root = tmp_path / "correction"
    hook = CorrectionHook(strategy, 1, root, resolved_dict(cfg.expert))
    job = RolloutJob(rollout_parts, dict(simulator=sim, memory=resolved_dict(cfg.memory), policy=FORWARD, num_envs=2,
                                         expert=resolved_dict(cfg.expert), hooks=[hook], per_step=True))
    assert collect_corrections(job, root, episodes, 16, num_workers=1, round_episodes=2) == 16
    write_qa_set(SIMULATORS.build(sim), tmp_path, frames_per_scene=2, seed=0)
    correction, qa = CorrectionSamples([root]), QASamples(tmp_path)
    train, counts = mixture(correction, {"vlqa": (qa, 0.5)}, seed=0)
    assert counts == {"correction": 16, "vlqa": 8} and len(train) == 24

    corpus = [e.instruction.instruction_text for e in episodes] + [s["question"] + " " + s["answer"] for s in qa.qa]
    policy = VLMPolicy(corpus=corpus, **TINY)
    probe = Subset(train, np.arange(0, 24, 3).tolist())
    before = probe_loss(policy, probe)
    fit(policy, train, None, {"accelerator": "cpu", "max_steps": 20, "enable_progress_bar": False,
                              "enable_model_summary": False, "enable_checkpointing": True},
        {"lr_lm": 3e-3, "lr_vision": 1e-3}, {"batch_size": 4, "augment": True, "seed": 0}, ckpt_dir=tmp_path / "ckpt")
    after = probe_loss(policy, probe)
    assert after < 0.8 * before


def test_correction_episodes_label_the_pairs_steps_for_a_recurrent_policy(setup, tmp_path):
    cfg, _, episodes = setup
    sim = resolved_dict(cfg.simulator)
    strategy = CORRECTIONS.build({"name": "trust_region", "tau": 3.0})
    root = tmp_path / "correction"
    hook = CorrectionHook(strategy, 1, root, resolved_dict(cfg.expert))
    job = RolloutJob(rollout_parts, dict(simulator=sim, memory=resolved_dict(cfg.memory), policy=FORWARD, num_envs=2,
                                         expert=resolved_dict(cfg.expert), hooks=[hook], per_step=True,
                                         encoder_loader=None))
    collect_corrections(job, root, episodes, 12, num_workers=1, round_episodes=2)
    policy = Seq2SeqPolicy(corpus=[e.instruction.instruction_text for e in episodes], frame_dim=8, depth_grid=2,
                           hidden=16, word_dim=8, text_hidden=8, tokenizer_vocab_size=300, device="cpu")
    data = CorrectionEpisodes([root], lambda store: cached_frame_features(policy, store))
    pairs = CorrectionSamples([root])
    assert 1 <= len(data) <= len(pairs) == 12
    labelled = 0
    for i in range(len(data)):
        sample, (s, e, stored) = data[i], data.index[i]
        steps = {p.t: int(p.expert_action) for p in stored}
        assert len(sample.target) == max(steps) + 1 == len(sample.recent_features) - 1
        assert {t for t, w in enumerate(sample.target_weights) if w} == set(steps)
        assert all(int(sample.target[t]) == a for t, a in steps.items())
        labelled += len(steps)
    assert labelled == 12
    with torch.no_grad():
        loss, _ = policy.loss(policy.collate([data[i] for i in range(len(data))]))
    assert torch.isfinite(loss)


def test_correction_pairs_read_a_frozen_towers_cached_features_like_their_frames(setup, tmp_path):
    """With ``freeze_vision`` ECF trains on the frames' cached features, as SFT does: same samples,
    same loss as from the pixels, and no pixels (so no augmentation SFT never saw)."""
    cfg, _, episodes = setup
    strategy = CORRECTIONS.build({"name": "trust_region", "tau": 3.0})
    root = tmp_path / "correction"
    job = RolloutJob(rollout_parts, dict(simulator=resolved_dict(cfg.simulator), memory=resolved_dict(cfg.memory), policy=FORWARD,
                                         num_envs=2, expert=resolved_dict(cfg.expert), per_step=True,
                                         hooks=[CorrectionHook(strategy, 1, root, resolved_dict(cfg.expert))]))
    collect_corrections(job, root, episodes, 8, num_workers=1, round_episodes=2)
    policy = VLMPolicy(corpus=[e.instruction.instruction_text for e in episodes], **TINY)
    pixels = CorrectionSamples([root])
    cached = CorrectionSamples([root], lambda store: cached_frame_features(policy, store))
    assert len(cached) == len(pixels) == 8
    for a, b in zip((pixels[i] for i in range(8)), (cached[i] for i in range(8))):
        assert b.recent_rgb.shape[0] == b.memory_rgb.shape[0] == 0
        assert len(b.recent_features) == len(a.recent_rgb) and len(b.memory_features) == len(a.memory_rgb)
        assert (b.target, b.history, b.t) == (a.target, a.history, a.t)
    with torch.no_grad():
        from_pixels = float(policy.loss(policy.collate([pixels[i] for i in range(8)]))[0])
        from_cache = float(policy.loss(policy.collate([cached[i] for i in range(8)]))[0])
    assert from_cache == pytest.approx(from_pixels, rel=1e-2)  # float16 cache


def test_vlqa_samples_read_cached_features_like_their_frames(setup, tmp_path):
    cfg, _, episodes = setup
    write_qa_set(SIMULATORS.build(resolved_dict(cfg.simulator)), tmp_path, frames_per_scene=1, seed=0)
    pixels = QASamples(tmp_path)
    policy = VLMPolicy(corpus=[e.instruction.instruction_text for e in episodes] + [q["answer"] for q in pixels.qa], **TINY)
    cached = QASamples(tmp_path, policy.frame_features)
    n = len(pixels)
    assert all(cached[i].recent_rgb.shape[0] == 0 and len(cached[i].recent_features) == 1 for i in range(n))
    with torch.no_grad():
        from_pixels = float(policy.loss(policy.collate([pixels[i] for i in range(n)]))[0])
        from_cache = float(policy.loss(policy.collate([cached[i] for i in range(n)]))[0])
    assert from_cache == pytest.approx(from_pixels, rel=1e-2)  # float16 cache
