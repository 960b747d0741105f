"""The stream-packed ``vlm`` (``packing=True``): training forward and cached inference agree, the
attention mask is the loop, the streams stay bounded, and the plan refuses malformed rows; on the
tiny LLaVA at two poolings and on a tiny LLaVA-OneVision, the paper's model class."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from policy_helpers import INSTRUCTIONS, TINY, episode, frames
from transformers import LlavaOnevisionConfig, LlavaOnevisionForConditionalGeneration

from decovln.core.actions import CHUNK_SIZE, Action
from decovln.core.interfaces import PolicyContext
from decovln.core.interfaces import POLICIES
from decovln.core.registry import RegistryError
from decovln.core.types import AgentState, Decision, EpisodeSequence
from decovln.pipeline.graph import sft
from decovln.plugins.policies.vlm import PackedVLMPolicy, VLMPolicy
from decovln.plugins.policies.vlm.packing import PlanBuilder
from tests.conftest import compose_config

STEPS = 30
HAS_BF16 = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
DECISIONS = {4: [], 9: [0, 3], 17: [1, 5, 8], 25: [2, 10, 20], 30: [0, 11, 22]}  # t -> memory frames


def onevision_policy(directory) -> VLMPolicy:
    """The packed policy on the paper's model class (``conf/policy/llava_video_7b.yaml`` loads a
    LLaVA-OneVision checkpoint): a tiny ``LlavaOnevisionForConditionalGeneration`` with the tiny
    LLaVA's tokenizer and sizes, saved as a hub-format checkpoint and loaded through ``pretrained``."""
    tiny = VLMPolicy(corpus=INSTRUCTIONS, pool=2, history=8, vocabulary="symbols", **TINY)
    c = tiny.model.config
    config = LlavaOnevisionConfig(text_config=c.text_config.to_dict(), vision_config=c.vision_config.to_dict(),
                                  image_token_id=c.image_token_id, vision_feature_layer=c.vision_feature_layer,
                                  vision_feature_select_strategy=c.vision_feature_select_strategy,
                                  image_grid_pinpoints=[[c.vision_config.image_size] * 2], tie_word_embeddings=False)
    torch.manual_seed(0)
    LlavaOnevisionForConditionalGeneration(config).save_pretrained(directory)
    tiny.tokenizer.save_pretrained(directory)
    return PackedVLMPolicy(pretrained=str(directory), pool=2, history=8, vocabulary="symbols", device="cpu")


@pytest.fixture(scope="module", params=["pool2", "pool1", "onevision"])
def packed(request, tmp_path_factory):
    if request.param == "onevision":
        policy = onevision_policy(tmp_path_factory.mktemp("onevision"))
        assert isinstance(policy.model, LlavaOnevisionForConditionalGeneration)
        return policy
    return PackedVLMPolicy(corpus=INSTRUCTIONS, pool=int(request.param[-1]), history=8, vocabulary="symbols", **TINY)


@pytest.fixture(scope="module")
def stream():
    """One synthetic episode: frames, executed actions, and token masks of its memory frames."""
    rng = np.random.default_rng(0)
    actions = tuple(int(a) for a in rng.integers(1, 4, STEPS))
    masks = {t: rng.random((len(m), 16)) > 0.3 if m else None for t, m in DECISIONS.items()}
    return frames(1, STEPS + 1), actions, masks


def sequence(history, actions, masks, instruction=INSTRUCTIONS[0]) -> EpisodeSequence:
    padded = (*actions, 0, 0, 0, 0)
    decisions = [Decision(t, [Action(a) for a in padded[t: t + CHUNK_SIZE]], m, masks[t]) for t, m in DECISIONS.items()]
    return EpisodeSequence(instruction, actions, decisions, rgb=np.stack([f.rgb for f in history]), episode_id="a")


def contexts(history, actions, masks, eid="a", instruction=INSTRUCTIONS[0]) -> list[PolicyContext]:
    return [PolicyContext(episode(eid, instruction), t, AgentState(np.zeros(2), 0.0), [history[i] for i in m],
                          history[max(0, t - 3): t + 1], actions=actions[:t], memory_token_mask=masks[t])
            for t, m in DECISIONS.items()]


def first_answer_logits(policy: VLMPolicy, seq: EpisodeSequence, training: bool = False) -> torch.Tensor:
    """The training forward's logits of each decision's first answer token ``[decisions, vocab]``,
    with the model in eval mode (or train mode; it is left in eval mode)."""
    batch = policy.collate([seq])
    policy.model.train(training)
    try:
        with torch.no_grad():
            logits = policy._packed_logits(batch)
    finally:
        policy.model.eval()
    decision = batch["label_decision"]
    return logits[[int((decision == i).nonzero()[0]) for i in range(len(seq.decisions))]]


def test_the_training_forward_equals_cached_inference(packed, stream):
    history, actions, masks = stream
    trained = first_answer_logits(packed, sequence(history, actions, masks))
    packed.reset(1)
    streamed = torch.cat([packed.answer_logits([c]) for c in contexts(history, actions, masks)])
    torch.testing.assert_close(streamed, trained, atol=1e-5, rtol=1e-4)


def test_decision_scores_are_the_losses_accuracy_and_answer_likelihood_per_decision(packed, stream):
    history, actions, masks = stream
    seqs = [sequence(history, actions, masks), sequence(history, actions, masks, INSTRUCTIONS[1])]
    correct, logp = packed.decision_scores(seqs)
    assert correct.shape == logp.shape == (2 * len(DECISIONS),) and (logp < 0).all()
    batch = packed.collate(seqs)
    with torch.no_grad():
        _, accuracy = packed.loss(batch)
        logits = packed._packed_logits(batch)
    decision, labels = batch["label_decision"], batch["labels"]
    token_logp = torch.log_softmax(logits, -1).gather(1, labels[:, None])[:, 0]
    hits = logits.argmax(-1) == labels
    for i in range(2 * len(DECISIONS)):
        assert bool(correct[i]) == bool(hits[decision == i].all())
        assert logp[i] == pytest.approx(float(token_logp[decision == i].sum()), abs=1e-4)
    assert float(accuracy) == pytest.approx(correct.mean())
    # logits whose argmax is every labelled token: every decision counts as exact
    forced = logits.clone()
    forced[torch.arange(len(labels)), labels] = 1e4
    assert bool(packed._exact_answers(forced, labels, decision).all())


def test_keys_prepared_as_frames_arrive_give_the_decisions_act_alone_gives(packed, stream):
    """``prepare`` at every frame (as the server calls it while the robot moves) stores each frame's
    and action's keys on arrival; the decisions then compute only their answers, and equal act's."""
    history, actions, masks = stream
    decisions = contexts(history, actions, masks)
    packed.reset(1)
    alone = torch.cat([packed.answer_logits([c]) for c in decisions])
    packed.reset(1)
    prepared, at = [], {c.t: c for c in decisions}
    for t in range(STEPS + 1):
        so_far = PolicyContext(episode("a", INSTRUCTIONS[0]), t, AgentState(np.zeros(2), 0.0), [], history[max(0, t - 3): t + 1],
                               actions=actions[:t])
        packed.prepare([so_far])
        s = packed.streams.streams["a"]
        assert s.frames() == set(range(t + 1)) and len(s.actions) == t and t in s.full
        if t in at:
            held = s.nbytes()
            prepared.append(packed.answer_logits([at[t]]))
            assert s.nbytes() == held  # nothing was left to store at the decision
    torch.testing.assert_close(torch.cat(prepared), alone, atol=1e-5, rtol=1e-4)


def test_a_frame_reaches_a_decision_only_through_its_selection_or_the_recent_window(packed, stream):
    history, actions, masks = stream
    before = first_answer_logits(packed, sequence(history, actions, masks))
    flip = lambda t: [dataclasses.replace(f, rgb=255 - f.rgb) if f.t == t else f for f in history]  # noqa: E731
    # recent windows: 1-4, 6-9, 14-17, 22-25, 27-30; memory: see DECISIONS
    torch.testing.assert_close(first_answer_logits(packed, sequence(flip(12), actions, masks)), before)
    after = first_answer_logits(packed, sequence(flip(10), actions, masks))  # selected at t = 25 only
    torch.testing.assert_close(after[[0, 1, 2, 4]], before[[0, 1, 2, 4]])
    assert not torch.allclose(after[3], before[3])
    after = first_answer_logits(packed, sequence(flip(28), actions, masks))  # recent at t = 30 only
    torch.testing.assert_close(after[:4], before[:4])
    assert not torch.allclose(after[4], before[4])


def test_the_instruction_and_the_history_window_reach_the_decisions(packed, stream):
    history, actions, masks = stream
    before = first_answer_logits(packed, sequence(history, actions, masks))
    other = first_answer_logits(packed, sequence(history, actions, masks, INSTRUCTIONS[1]))
    assert not torch.allclose(other, before)
    changed = tuple(a % 3 + 1 if t == 20 else a for t, a in enumerate(actions))  # another move at step 20
    after = first_answer_logits(packed, sequence(history, changed, masks))
    torch.testing.assert_close(after[:3], before[:3])  # decided before step 20
    assert not torch.allclose(after[3], before[3]) and not torch.allclose(after[4], before[4])


def answer_logits_in_training(policy: VLMPolicy, seq: EpisodeSequence, dropout: float) -> torch.Tensor:
    """``first_answer_logits`` of the training forward (``history_dropout`` applies there only)."""
    policy.history_dropout = dropout
    try:
        return first_answer_logits(policy, seq, training=True)
    finally:
        policy.history_dropout = 0.0


@pytest.mark.parametrize("packed", ["pool2"], indirect=True)  # pooling plays no part
def test_history_dropout_hides_the_executed_actions_in_training_only(packed, stream):
    history, actions, masks = stream
    changed = tuple(a % 3 + 1 if t in (3, 20) else a for t, a in enumerate(actions))
    own, other = sequence(history, actions, masks), sequence(history, changed, masks)
    # dropped for every decision: the actions never reach an answer, whatever they were
    torch.testing.assert_close(answer_logits_in_training(packed, other, 1.0), answer_logits_in_training(packed, own, 1.0))
    # in eval mode the option does nothing: every decision after step 3 reads the changed actions
    packed.history_dropout = 1.0
    try:
        before, after = first_answer_logits(packed, own), first_answer_logits(packed, other)
    finally:
        packed.history_dropout = 0.0
    assert not any(torch.allclose(after[i], before[i]) for i in range(1, len(DECISIONS)))
    # at 0.5 each decision draws once: some read the actions, some do not
    torch.manual_seed(0)
    half = answer_logits_in_training(packed, other, 0.5)
    dropped = answer_logits_in_training(packed, other, 1.0)
    hidden = [torch.allclose(half[i], dropped[i]) for i in range(1, len(DECISIONS))]
    assert any(hidden) and not all(hidden)


def test_packing_builds_the_packed_sibling_from_the_same_name_and_options():
    """``policy=vlm`` with ``packing=true`` builds a ``PackedVLMPolicy`` (registry name, options and
    ``load`` unchanged; options checked against ``vlm``'s); each class refuses the other's mode."""
    node = {"name": "vlm", "corpus": INSTRUCTIONS, "history": 8, **TINY}
    packed, plain = POLICIES.build({**node, "packing": True}), POLICIES.build(node)
    assert type(packed) is PackedVLMPolicy and packed.trains_on == "sequences"
    assert type(plain) is VLMPolicy and plain.trains_on == "chunks"
    with pytest.raises(RegistryError, match="unknown option.*packng"):
        POLICIES.build({**node, "packng": True})
    assert VLMPolicy.trains_sequences({"packing": True}) and not VLMPolicy.trains_sequences({"packing": False})
    assert "packing" not in VLMPolicy.key_options({"packing": False, "pool": 2, "history_dropout": 0.0})
    with pytest.raises(ValueError, match="packing=true is PackedVLMPolicy"):
        VLMPolicy(corpus=INSTRUCTIONS, packing=True, **TINY)
    with pytest.raises(ValueError, match="packing=false is VLMPolicy's per-decision prompt"):
        PackedVLMPolicy(corpus=INSTRUCTIONS, packing=False, **TINY)


def test_history_dropout_needs_packing_and_a_probability():
    with pytest.raises(ValueError, match="history_dropout=0.5 .*packing=true"):
        VLMPolicy(corpus=INSTRUCTIONS, history=8, history_dropout=0.5, **TINY)
    with pytest.raises(ValueError, match=r"history_dropout=1.5 must be in \[0, 1\]"):
        PackedVLMPolicy(corpus=INSTRUCTIONS, history=8, history_dropout=1.5, **TINY)


def two_episodes(stream) -> tuple[EpisodeSequence, EpisodeSequence]:
    """The stream's episode and one with its actions reversed and another instruction."""
    history, actions, masks = stream
    a = sequence(history, actions, masks)
    return a, dataclasses.replace(sequence(history, actions[::-1], masks, INSTRUCTIONS[1]), episode_id="b")


def own_row(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A contrast batch without its swapped row (the keys prefixed ``swap_``)."""
    return {k: v for k, v in batch.items() if not k.startswith("swap_")}


def test_instruction_contrast_adds_the_swapped_rows_term_in_training_only(stream):
    """With ``instruction_contrast`` a batch also holds its episodes with each other's instructions;
    in training the loss adds ``λ · mean softplus(log p_swapped − log p_own)`` over the decisions
    (their answers' log-likelihoods, as ``decision_scores`` gives them); in eval mode, and for a
    batch of one episode (no other instruction), the loss is the cross-entropy alone."""
    policy = PackedVLMPolicy(corpus=INSTRUCTIONS, pool=2, history=8, vocabulary="symbols",
                       instruction_contrast=0.5, **TINY)
    assert policy.min_batch_size == 2
    a, b = two_episodes(stream)
    batch = policy.collate([a, b])
    plain = own_row(batch)
    assert len(plain) < len(batch) and "swap_packed_ids" not in policy.collate([a])
    _, own = policy.decision_scores([a, b])
    _, swapped = policy.decision_scores([dataclasses.replace(a, instruction=b.instruction),
                                         dataclasses.replace(b, instruction=a.instruction)])
    expected = 0.5 * float(torch.nn.functional.softplus(torch.from_numpy(swapped - own)).mean())
    with torch.no_grad():
        policy.model.train()
        try:
            (contrast, accuracy), (alone, plain_accuracy) = policy.loss(batch), policy.loss(plain)
        finally:
            policy.model.eval()
        assert float(contrast - alone) == pytest.approx(expected, rel=1e-4) and expected > 0
        assert float(accuracy) == float(plain_accuracy)
        assert float(policy.loss(batch)[0]) == pytest.approx(float(policy.loss(plain)[0]), abs=1e-6)


def test_instruction_contrast_rows_draw_the_same_history_dropout(stream):
    """With ``history_dropout`` too, the swapped row hides the executed actions of the same
    decisions as the own row: its term is that of both rows drawn from one generator state."""
    policy = PackedVLMPolicy(corpus=INSTRUCTIONS, pool=2, history=8, vocabulary="symbols",
                       instruction_contrast=0.5, history_dropout=0.5, **TINY)
    batch = policy.collate(list(two_episodes(stream)))
    plain = own_row(batch)
    swap = {k.removeprefix("swap_"): v for k, v in batch.items() if k.startswith("swap_")}

    def drawn(row: dict[str, torch.Tensor], seed: int) -> torch.Tensor:
        torch.manual_seed(seed)
        return policy._packed_logits(row)

    def answer_logp(logits: torch.Tensor, row: dict[str, torch.Tensor]) -> torch.Tensor:
        return PackedVLMPolicy._decision_logp(logits, row["labels"], row["label_decision"])

    policy.model.train()
    try:
        with torch.no_grad():
            torch.manual_seed(3)
            loss = float(policy.loss(batch)[0])
            torch.manual_seed(3)
            cross_entropy = float(policy.loss(plain)[0])
            own = answer_logp(drawn(plain, 3), plain)
            same, other = (answer_logp(drawn(swap, seed), swap) for seed in (3, 4))
    finally:
        policy.model.eval()
    term, unmatched = (0.5 * float(torch.nn.functional.softplus(lp - own).mean()) for lp in (same, other))
    # another draw for the swapped row gives another term; the loss holds the matched draw's
    assert abs((loss - cross_entropy) - term) < abs(unmatched - term) / 10


def test_instruction_contrast_needs_packing_and_batches_of_two(tmp_path):
    with pytest.raises(ValueError, match="instruction_contrast=1.0 .*packing=true"):
        VLMPolicy(corpus=INSTRUCTIONS, history=8, instruction_contrast=1.0, **TINY)
    with pytest.raises(ValueError, match="instruction_contrast=-1.0 must be >= 0"):
        PackedVLMPolicy(corpus=INSTRUCTIONS, history=8, instruction_contrast=-1.0, **TINY)
    policy = PackedVLMPolicy(corpus=INSTRUCTIONS, history=8, instruction_contrast=1.0, **TINY)
    cfg = compose_config(["policy=vlm", "sft.sequence_batch_size=1"], runs_dir=tmp_path)
    with pytest.raises(ValueError, match="sft.sequence_batch_size=1: policy 'vlm' .*>= 2 samples"):
        sft.data_options(cfg, policy)
    assert sft.data_options(compose_config(["policy=vlm"], runs_dir=tmp_path), policy)["batch_size"] == 2


def test_act_is_independent_of_batching_and_streams_stay_bounded(packed, stream):
    history, actions, masks = stream
    first, second = contexts(history, actions, masks, "a"), contexts(frames(2, STEPS + 1), actions, masks, "b")
    packed.reset(2)
    together = [packed.act([a, b]) for a, b in zip(first, second)]
    packed.reset(2)
    alone = [[packed.act([a])[0], packed.act([b])[0]] for a, b in zip(first, second)]
    assert [[c.actions for c in pair] for pair in together] == [[c.actions for c in pair] for pair in alone]
    held = frozenset({0, 11, 22, 27, 28, 29, 30})
    packed.act([dataclasses.replace(first[-1], held_frames=held)])
    s = packed.streams.streams["a"]
    assert s.frames() <= held and len(s.actions) == 30
    if packed.layout.pooled:  # frames older than the recent window keep their pooled tokens only
        assert set(s.full) == {27, 28, 29, 30}
    held_bytes = packed.episode_nbytes("a")  # what a served session's byte budget counts for the policy
    assert held_bytes >= s.nbytes() > 0 and packed.episode_nbytes("nobody") == 0
    packed.end_episode("a")
    assert "a" not in packed.streams.streams and "b" in packed.streams.streams
    assert packed.episode_nbytes("a") == 0 < packed.episode_nbytes("b")


def test_the_per_decision_prompt_counts_its_cached_tokens(stream):
    history, actions, masks = stream
    policy = VLMPolicy(corpus=INSTRUCTIONS, packing=False, history=8, vocabulary="symbols", **TINY)
    policy.act(contexts(history, actions, masks, "a")[:2])
    cached = [t for k, t in policy.frame_cache.tokens.items() if k[0] == "a"]
    assert policy.episode_nbytes("a") == sum(t.numel() * t.element_size() for t in cached) > 0
    policy.end_episode("a")
    assert policy.episode_nbytes("a") == 0


@pytest.mark.slow
def test_training_steps_lower_the_loss_and_save_load_keeps_packing(packed, stream, tmp_path):
    history, actions, masks = stream
    if isinstance(packed.model, LlavaOnevisionForConditionalGeneration):  # a fresh model of the fixture's class
        packed = onevision_policy(tmp_path / "onevision")
    else:
        packed = PackedVLMPolicy(corpus=INSTRUCTIONS, pool=packed.pool, history=8, vocabulary="symbols", **TINY)
    batch = packed.collate([sequence(history, actions, masks)])
    model = packed.model
    model.train()
    optimizer = torch.optim.AdamW([p for g in packed.parameter_groups(3e-3, None) for p in g["params"]], lr=1e-2)
    losses = []
    for _ in range(15):
        loss, _ = packed.loss(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        losses.append(float(loss))
    model.eval()
    assert losses[-1] < 0.5 * losses[0]
    packed.save(tmp_path / "p")
    loaded = VLMPolicy.load(tmp_path / "p", device="cpu")
    assert isinstance(loaded, PackedVLMPolicy) and loaded.options["packing"] and loaded.trains_on == "sequences"
    torch.testing.assert_close(first_answer_logits(loaded, sequence(history, actions, masks)),
                               first_answer_logits(packed, sequence(history, actions, masks)))


def test_a_plan_needs_every_token_to_be_a_query_once():
    b = PlanBuilder()
    rows = b.new(3)
    b.block("x", rows[:2])
    with pytest.raises(ValueError, match="3 tokens but 2 queries"):
        b.build()


def test_packing_refuses_the_instruction_after_the_frames():
    with pytest.raises(ValueError, match="instruction_position='after' needs packing=false"):
        PackedVLMPolicy(corpus=INSTRUCTIONS, instruction_position="after", **TINY)


@pytest.mark.parametrize("bf16", [False, pytest.param(True, marks=pytest.mark.skipif(not HAS_BF16, reason="no bf16 kernels"))])
def test_packed_gradients_repeat_bit_for_bit(packed, stream, bf16):
    """The gathers of the block-sparse attention sum their gradients in a fixed order, so SFT repeats,
    in float32 and under ``precision: auto``'s bf16 autocast."""
    history, actions, masks = stream
    batch = packed.collate([sequence(history, actions, masks), sequence(frames(3, STEPS + 1), actions, masks)])

    def gradients() -> torch.Tensor:
        packed.model.zero_grad()
        packed.model.train()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = packed.loss(batch)[0]
        loss.backward()
        packed.model.eval()
        return torch.cat([p.grad.flatten() for p in packed.model.parameters() if p.grad is not None])

    assert torch.equal(gradients(), gradients())


BF16_TOLERANCE = {"atol": 2e-2, "rtol": 2e-2}
"""How far the training forward under ``precision: auto``'s bf16 autocast may stray from float32 cached
inference (bfloat16 keeps 8 bits of mantissa, 0.4 % a rounding; measured: at most 0.0042 on logits
of magnitude up to 1.5 on these models)."""



@pytest.mark.skipif(not HAS_BF16, reason="this CPU has no bfloat16 kernels")
def test_the_bf16_training_forward_stays_within_its_tolerance_of_float32_inference(packed, stream):
    history, actions, masks = stream
    with torch.autocast("cpu", dtype=torch.bfloat16):
        trained = first_answer_logits(packed, sequence(history, actions, masks))
    packed.reset(1)
    streamed = torch.cat([packed.answer_logits([c]) for c in contexts(history, actions, masks)])
    assert trained.dtype == torch.float32  # the packed attention and the head's logits leave autocast in float32
    torch.testing.assert_close(trained, streamed, **BF16_TOLERANCE)
