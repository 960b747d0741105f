"""The seq2seq reference policy: acting step by step equals the teacher-forced training pass, state
per episode, persistence, loss masking, and that it learns to follow an instruction."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from policy_helpers import INSTRUCTIONS, episode

from decovln.core.actions import Action
from decovln.core.input_edits import blank_frame
from decovln.core.interfaces import PolicyContext
from decovln.core.types import AgentState, FrameRecord, TrainingSample
from decovln.pipeline.training.fit import fit
from decovln.plugins.policies.seq2seq import Seq2SeqPolicy

SMALL = dict(frame_dim=8, depth_grid=2, hidden=32, word_dim=16, text_hidden=16, dropout=0.0,
             tokenizer_vocab_size=300, device="cpu")


def records(seed: int, count: int) -> list[FrameRecord]:
    rng = np.random.default_rng(seed)
    return [FrameRecord(t, rng.integers(0, 256, (16, 16, 3), dtype=np.uint8),
                        depth=rng.uniform(0.2, 4.0, (16, 16, 1)).astype(np.float32),
                        embedding=rng.standard_normal(8).astype(np.float32)) for t in range(count)]


def run(policy: Seq2SeqPolicy, eid: str, text: str, frames: list[FrameRecord], actions: list[int] | None = None):
    """Ask the policy at every step (recent = the last 4 frames); execute ``actions`` or its own."""
    ep, done, logits = episode(eid, text), [], []
    for t in range(len(frames)):
        context = PolicyContext(ep, t, AgentState(np.zeros(2), 0.0), [], frames[max(0, t - 3): t + 1], tuple(done))
        chosen = policy.act([context])[0].actions[0]
        logits.append(policy._running[eid].logits.clone())
        done.append(int(actions[t]) if actions is not None else int(chosen))
    return done, torch.stack(logits)


def episode_sample(text: str, frames: list[FrameRecord], actions: list[int], policy: Seq2SeqPolicy, **kw) -> TrainingSample:
    empty = np.zeros((0, 16, 16, 3), np.uint8)
    return TrainingSample(text, empty, empty, [Action(a) for a in actions], history=tuple(actions),
                          recent_features=policy.frame_features(frames), **kw)


@pytest.fixture(scope="module")
def policy() -> Seq2SeqPolicy:
    return Seq2SeqPolicy(corpus=INSTRUCTIONS, **SMALL)


def test_acting_step_by_step_equals_the_teacher_forced_pass(policy):
    frames = records(0, 9)
    executed = [1, 1, 2, 3, 1, 1, 2, 1, 0]
    _, stepwise = run(policy, "a", INSTRUCTIONS[0], frames, executed)
    batch = policy.collate([episode_sample(INSTRUCTIONS[0], frames, executed, policy)])
    with torch.no_grad():
        logits, _ = policy.model(batch["frames"], batch["prev"], policy.model.encode_text(batch["text"], batch["text_mask"]), batch["text_mask"])
    assert torch.allclose(logits[0], stepwise, atol=1e-5)


def test_an_instructions_encoding_does_not_depend_on_padding(policy):
    ids, mask = policy._tokens([INSTRUCTIONS[0], INSTRUCTIONS[1] + " " + INSTRUCTIONS[2]])
    alone_ids, alone_mask = policy._tokens([INSTRUCTIONS[0]])
    assert ids.shape[1] > alone_ids.shape[1]
    with torch.no_grad():
        padded = policy.model.encode_text(ids, mask)[0, : alone_ids.shape[1]]
        alone = policy.model.encode_text(alone_ids, alone_mask)[0]
    assert torch.allclose(padded, alone, atol=1e-6)


def test_state_is_per_episode_and_batching_does_not_change_actions(policy):
    a, b = records(1, 6), records(2, 6)
    policy.reset(2)
    alone = [run(policy, "x", INSTRUCTIONS[0], a)[0], run(policy, "y", INSTRUCTIONS[1], b)[0]]
    policy.reset(2)
    together, done = [[], []], [[], []]
    for t in range(6):
        contexts = [PolicyContext(episode(eid, INSTRUCTIONS[i]), t, AgentState(np.zeros(2), 0.0), [],
                                  frames[max(0, t - 3): t + 1], tuple(done[i]))
                    for i, (eid, frames) in enumerate([("x", a), ("y", b)])]
        for i, chunk in enumerate(policy.act(contexts)):
            done[i].append(int(chunk.actions[0]))
            together[i].append(int(chunk.actions[0]))
    assert together == alone
    again, _ = run(policy, "x", INSTRUCTIONS[0], a)  # t went back to 0: a new run starts from scratch
    assert again == alone[0]
    policy.end_episode("x")
    assert "x" not in policy._running


def test_a_frame_it_never_saw_is_an_error(policy):
    frames = records(3, 10)
    ep = episode("gap", INSTRUCTIONS[0])
    policy.act([PolicyContext(ep, 0, AgentState(np.zeros(2), 0.0), [], frames[:1], ())])
    with pytest.raises(ValueError, match="frame 1 is not in context.recent"):
        policy.act([PolicyContext(ep, 8, AgentState(np.zeros(2), 0.0), [], frames[5:9], (1,) * 8)])


def test_features_of_a_blank_frame_are_zero_and_sizes_are_checked(policy):
    frame = records(4, 1)[0]
    features = policy.frame_features([frame, blank_frame(frame)])
    assert features.shape == (2, 8 + 4) and features[0].any() and not features[1].any()
    with pytest.raises(ValueError, match="policy.frame_dim"):
        policy.frame_features([dataclasses.replace(frame, embedding=np.zeros(5, np.float32))])


def test_unlabelled_steps_carry_no_loss(policy):
    frames, actions = records(5, 7), [1, 2, 2, 1, 3, 1, 0]
    weights = np.array([1, 1, 0, 0, 1, 1, 1], np.float32)
    base = episode_sample(INSTRUCTIONS[2], frames, actions, policy, target_weights=weights)
    other = dataclasses.replace(base, target=[Action(a) for a in [1, 2, 0, 0, 3, 1, 0]])
    with torch.no_grad():
        assert float(policy.loss(policy.collate([base]))[0]) == pytest.approx(float(policy.loss(policy.collate([other]))[0]))


def test_save_and_load_act_the_same(policy, tmp_path):
    frames = records(6, 5)
    policy.reset(1)
    before, _ = run(policy, "s", INSTRUCTIONS[1], frames)
    policy.save(tmp_path)
    loaded = Seq2SeqPolicy.load(tmp_path, device="cpu")
    assert run(loaded, "s", INSTRUCTIONS[1], frames)[0] == before
    with pytest.raises(FileNotFoundError, match="model.safetensors"):
        Seq2SeqPolicy.load(tmp_path / "missing")


def test_it_learns_to_follow_the_instruction(tmp_path):
    """Same frames, two instructions, two action sequences: only the instruction tells them apart."""
    texts = ["turn left at the end", "turn right at the end"]
    policy = Seq2SeqPolicy(corpus=texts * 5, **SMALL)
    frames = records(7, 6)
    plans = {texts[0]: [1, 1, 1, 2, 2, 0], texts[1]: [1, 1, 1, 3, 3, 0]}
    data = [episode_sample(text, frames, plan, policy) for text, plan in plans.items()] * 8
    fit(policy, data, None, {"max_epochs": 30, "accelerator": "cpu", "devices": 1, "enable_progress_bar": False,
                             "enable_model_summary": False},
        {"lr_lm": 3e-3, "warmup_ratio": 0.0}, {"batch_size": 4, "augment": False}, ckpt_dir=tmp_path)
    for i, (text, plan) in enumerate(plans.items()):
        assert run(policy, f"e{i}", text, frames)[0] == plan


def test_long_instructions_are_cut_with_a_warning():
    short = Seq2SeqPolicy(corpus=INSTRUCTIONS, **{**SMALL, "max_instruction_tokens": 6})
    with pytest.warns(UserWarning, match=r"cut to its first 6 \(policy.max_instruction_tokens\)"):
        ids, mask = short._tokens([" ".join(INSTRUCTIONS * 10)])
    assert ids.shape[1] == 6 and mask.all()


def test_estimated_depth_replaces_the_sensor(tmp_path):
    """``depth_source=estimate`` reads the encoder's depth estimate, never the depth camera."""
    policy = Seq2SeqPolicy(corpus=INSTRUCTIONS, depth_source="estimate", **SMALL)
    frames = [dataclasses.replace(r, depth_estimate=np.full((4, 4), 1.0 + r.t, np.float32)) for r in records(5, 3)]
    moved = [dataclasses.replace(r, depth=r.depth * 3) for r in frames]
    feats = policy.frame_features(frames)
    assert np.array_equal(feats, policy.frame_features(moved))
    assert np.allclose(feats[:, 8:], np.log1p(1.0 + np.arange(3))[:, None])
    assert not np.array_equal(feats, Seq2SeqPolicy(corpus=INSTRUCTIONS, **SMALL).frame_features(frames))
    assert not policy.frame_features([blank_frame(frames[0])]).any()
    policy.save(tmp_path)
    assert Seq2SeqPolicy.load(tmp_path, device="cpu").options["depth_source"] == "estimate"
    with pytest.raises(ValueError, match="depth_source=estimate.*no depth estimate"):
        policy.frame_features(records(6, 1))
    with pytest.raises(ValueError, match="depth_source='lidar'; valid: sensor, estimate"):
        Seq2SeqPolicy(corpus=INSTRUCTIONS, depth_source="lidar", **SMALL)
