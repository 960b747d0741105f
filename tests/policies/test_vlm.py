"""The vlm policy: prompt, constrained decoding, vision-token cache, masks, pooling, persistence."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from policy_helpers import INSTRUCTIONS, TINY, context, episode, frames

from decovln.core.actions import CHUNK_SIZE, Action, parse_actions
from decovln.core.interfaces import POLICIES
from decovln.core.types import TrainingSample
from decovln.plugins.policies.vlm import VLMPolicy
from decovln.plugins.policies.vlm.prompt import SYSTEM_MESSAGE, valid_chunks


def batch(n_memory: list[int], seed: int = 0):
    out = []
    for i, k in enumerate(n_memory):
        history = frames(seed + i, k + 4)
        out.append(context(episode(f"ep{i}", INSTRUCTIONS[i % 3]), history, list(range(k))))
    return out


def test_prompt_has_the_papers_parts(policy):
    ids = policy.prompt.prompt("go to the kitchen", [16, 4], [16])
    text = policy.tokenizer.decode(ids)
    for part in (SYSTEM_MESSAGE, "go to the kitchen", "Move Forward 25cm", "Historical memory:", "Current observation:"):
        assert part in text
    assert ids.count(policy.prompt.image_id) == 36
    assert text.index("Historical memory:") < text.index("Current observation:")


def test_untrained_model_always_emits_valid_chunks(policy):
    contexts = batch([0, 3, 8, 1, 5])
    chunks = policy.act(contexts)
    valid = set(valid_chunks())
    assert len(chunks) == 5
    for chunk in chunks:
        assert not chunk.malformed and chunk.actions in valid
        assert len(chunk) == CHUNK_SIZE or chunk.actions[-1] == Action.STOP
        assert parse_actions(chunk.text, "words").actions == chunk.actions


def test_act_is_deterministic_and_independent_of_batching(policy):
    contexts = batch([2, 6, 0])
    together = policy.act(contexts)
    policy.reset(3)
    alone = [policy.act([c])[0] for c in contexts]
    assert [c.actions for c in together] == [c.actions for c in alone]
    policy.reset(3)
    assert [c.actions for c in policy.act(contexts)] == [c.actions for c in together]


def test_each_frame_is_encoded_once_per_episode(policy):
    encoded: list[int] = []
    hook = policy.model.model.vision_tower.register_forward_hook(lambda m, inp, out: encoded.append(len(inp[0])))
    try:
        policy.reset(2)
        histories = [frames(10, 20), frames(11, 20)]
        eps = [episode("a", INSTRUCTIONS[0]), episode("b", INSTRUCTIONS[1])]
        # memory selections that drop frames and pick them again later (as AMR may)
        selections = [([], 4), ([0, 2], 8), ([1, 3, 5], 12), ([0, 2, 9], 16), ([4, 11], 20)]
        for memory, t in selections:
            policy.act([context(ep, h[:t], memory) for ep, h in zip(eps, histories)])
        assert sum(encoded) == 2 * 20
        before = sum(encoded)
        policy.act([context(eps[0], histories[0][:20], [0, 1, 2])])
        assert sum(encoded) == before  # frames of a live episode are never re-encoded
    finally:
        hook.remove()


def test_cache_keeps_episodes_that_sit_out_and_evicts_finished_ones(policy):
    policy.reset(2)
    policy.act(batch([2, 2]))
    assert {k[0] for k in policy.frame_cache.tokens} == {"ep0", "ep1"}
    policy.act([batch([2, 2])[1]])  # ep0 is mid-chunk: not asked, still running
    assert {k[0] for k in policy.frame_cache.tokens} == {"ep0", "ep1"}
    policy.end_episode("ep0")
    assert {k[0] for k in policy.frame_cache.tokens} == {"ep1"}


def test_token_masks_drop_tokens_and_change_the_input(policy):
    history = frames(3, 7)
    ep = episode("m", INSTRUCTIONS[2])
    sample = TrainingSample(INSTRUCTIONS[2], np.stack([f.rgb for f in history[:3]]),
                            np.stack([f.rgb for f in history[3:]]), [Action.MOVE_FORWARD, Action.STOP])
    grid = policy.grid * policy.grid
    mask = np.ones((3, grid), dtype=bool)
    mask[0, : grid // 2] = False
    mask[2] = False
    masked = TrainingSample(**{**sample.__dict__, "memory_token_mask": mask})
    full, part = policy.collate([sample]), policy.collate([masked])
    image_id = policy.prompt.image_id
    assert (full["input_ids"] == image_id).sum() - (part["input_ids"] == image_id).sum() == grid // 2 + grid
    with torch.no_grad():
        assert not torch.isclose(policy.loss(full)[0], policy.loss(part)[0])
    coarse = np.zeros((3, 4), dtype=bool)  # a 2x2 mask is resized onto the token grid
    coarse[:, 0] = True
    ctx = context(ep, history, [0, 1, 2], mask=coarse)
    tokens = policy._cached_tokens([ctx])[0]
    assert [len(t) for t in tokens[:3]] == [grid // 4] * 3


def test_pooling_shrinks_memory_frames_only():
    pooled = VLMPolicy(corpus=INSTRUCTIONS, pool=2, **TINY)
    history = frames(5, 9)
    tokens = pooled._cached_tokens([context(episode("p", INSTRUCTIONS[0]), history, [0, 1, 2])])[0]
    assert [len(t) for t in tokens] == [4, 4, 4, 16, 16, 16, 16]
    assert not pooled.act([context(episode("p", INSTRUCTIONS[0]), history, [0, 1, 2])])[0].malformed


def test_save_load_and_pretrained_give_identical_actions(policy, tmp_path):
    contexts = batch([3, 0, 5], seed=7)
    policy.reset(3)
    expected = [c.actions for c in policy.act(contexts)]
    policy.save(tmp_path / "vlm")
    loaded = VLMPolicy.load(tmp_path / "vlm", device="cpu")
    assert [c.actions for c in loaded.act(contexts)] == expected
    for a, b in zip(policy.model.state_dict().values(), loaded.model.state_dict().values()):
        assert torch.equal(a, b)
    built = POLICIES.build({"name": "vlm", "pretrained": str(tmp_path / "vlm"), "device": "cpu"})
    assert [c.actions for c in built.act(contexts)] == expected


def test_symbols_vocabulary():
    sym = VLMPolicy(corpus=INSTRUCTIONS, vocabulary="symbols", **TINY)
    chunk = sym.act(batch([1]))[0]
    assert not chunk.malformed and set(chunk.text.replace("STOP", "")) <= {"↑", "←", "→"}
    assert parse_actions(chunk.text, "symbols").actions == chunk.actions


def test_symbols_are_one_token_per_action_everywhere():
    sym = VLMPolicy(corpus=INSTRUCTIONS, vocabulary="symbols", history=6, **TINY)
    F, L, R, S = Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.STOP
    for chunk in ([F, F, L, R], [L, F, S], [S]):
        assert len(sym.prompt.answer(chunk)) == len(chunk) + 1  # + the end token
    assert sym.prompt.answer([F, L])[:2] == sym.prompt.answer([L, F])[:2][::-1]  # the same id wherever it stands
    with_history = sym.prompt.prompt("go", [], [4], history=[R, R, F, F, F, L, L, F])
    without = sym.prompt.prompt("go", [], [4], history=[])
    assert len(with_history) - len(without) == 6  # only the last 6 actions, one token each
    assert "Previous actions: →↑↑↑←←↑" not in sym.tokenizer.decode(with_history)
    assert "Previous actions: ↑↑↑←←↑" in sym.tokenizer.decode(with_history)


def test_history_reaches_the_prediction():
    sym = VLMPolicy(corpus=INSTRUCTIONS, vocabulary="symbols", history=8, **TINY)
    history = frames(3, 6)
    base = TrainingSample(INSTRUCTIONS[0], np.stack([f.rgb for f in history[:2]]),
                          np.stack([f.rgb for f in history[2:]]), [Action.TURN_LEFT] * 4, history=(1, 1, 2))
    other = dataclasses.replace(base, history=(3, 3, 3, 3, 1))
    with torch.no_grad():
        assert float(sym.loss(sym.collate([base]))[0]) != pytest.approx(float(sym.loss(sym.collate([other]))[0]), rel=1e-4)


def test_cached_frame_features_give_the_same_loss_as_frames(policy):
    history = frames(4, 7)
    memory, recent = np.stack([f.rgb for f in history[:3]]), np.stack([f.rgb for f in history[3:]])
    base = TrainingSample(INSTRUCTIONS[2], memory, recent, [Action.MOVE_FORWARD, Action.STOP])
    empty = np.zeros((0, *recent.shape[1:]), np.uint8)
    cached = dataclasses.replace(base, memory_rgb=empty, recent_rgb=empty, memory_features=policy.frame_features(history[:3]),
                                 recent_features=policy.frame_features(history[3:]))
    with torch.no_grad():
        from_frames = float(policy.loss(policy.collate([base]))[0])
        assert float(policy.loss(policy.collate([cached]))[0]) == pytest.approx(from_frames, rel=1e-2)  # float16 cache
    with pytest.raises(ValueError, match="mixes"):
        policy.collate([base, cached])


def test_trainable_parameters_all_get_gradients(policy):
    history = frames(8, 6)
    sample = TrainingSample(INSTRUCTIONS[0], np.stack([f.rgb for f in history[:2]]),
                            np.stack([f.rgb for f in history[2:]]), [Action.TURN_LEFT] * 4)
    policy.model.zero_grad()
    loss, _ = policy.loss(policy.collate([sample]))
    loss.backward()
    missing = [n for n, p in policy.model.named_parameters() if p.requires_grad and p.grad is None]
    policy.model.zero_grad()
    assert not missing


def test_answer_weights_follow_each_actions_tokens(policy):
    sym = VLMPolicy(corpus=INSTRUCTIONS, vocabulary="symbols", **TINY)
    for p in (policy, sym):
        chunk = [Action.TURN_LEFT, Action.MOVE_FORWARD, Action.STOP]
        weights = p.prompt.answer_weights(chunk, [3.0, 1.0, 5.0])
        ids = p.prompt.answer(chunk)
        assert len(weights) == len(ids) and weights[-1] == 1.0  # the end token
        first = len(p.prompt.answer(chunk[:1])) - 1
        assert set(weights[:first]) == {3.0} and weights[first] == 1.0 and 5.0 in weights


def test_target_weights_change_the_loss_and_unit_weights_do_not(policy):
    history = frames(9, 6)
    base = TrainingSample(INSTRUCTIONS[1], np.stack([f.rgb for f in history[:2]]),
                          np.stack([f.rgb for f in history[2:]]), [Action.TURN_LEFT, Action.MOVE_FORWARD, Action.STOP])
    with torch.no_grad():
        plain_loss, _ = policy.loss(policy.collate([base]))
        ones = dataclasses.replace(base, target_weights=np.ones(3, np.float32))
        assert float(policy.loss(policy.collate([ones]))[0]) == pytest.approx(float(plain_loss), rel=1e-6)
        heavy = dataclasses.replace(base, target_weights=np.array([1.0, 1.0, 50.0], np.float32))
        assert float(policy.loss(policy.collate([heavy]))[0]) != pytest.approx(float(plain_loss), rel=1e-3)
    with pytest.raises(ValueError, match="target_weights"):
        policy.collate([dataclasses.replace(base, target_weights=np.ones(2, np.float32))])


@pytest.fixture(scope="module")
def clip_checkpoint(tmp_path_factory):
    from transformers import CLIPConfig, CLIPModel

    tower = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2)
    config = CLIPConfig(text_config={**tower, "vocab_size": 100}, vision_config={**tower, "image_size": 32, "patch_size": 8},
                        projection_dim=16)
    torch.manual_seed(3)
    folder = tmp_path_factory.mktemp("clip") / "model"
    CLIPModel(config).save_pretrained(folder)
    return folder


def test_vision_init_copies_a_pretrained_clip_tower(clip_checkpoint, tmp_path):
    from transformers import CLIPModel

    source = CLIPModel.from_pretrained(clip_checkpoint).vision_model.state_dict()
    vlm = VLMPolicy(corpus=INSTRUCTIONS, vision_init=str(clip_checkpoint), **{**TINY, "patch_size": 16})
    assert vlm.grid == 4  # the checkpoint's sizes win over image_size / patch_size
    tower = vlm.model.model.vision_tower.state_dict()
    assert all(torch.equal(tower[k], v) for k, v in source.items())
    tokens = vlm._cached_tokens(batch([2]))[0]
    assert [len(t) for t in tokens] == [17] * 6  # CLS kept first: 1 + grid**2 tokens per frame
    vlm.pool = 2
    vlm.reset(1)
    pooled = vlm._cached_tokens(batch([2]))[0]
    assert [len(t) for t in pooled] == [5, 5, 17, 17, 17, 17]  # memory: CLS + 2x2 pooled patches
    vlm.pool = 1
    contexts = batch([3, 1], seed=4)
    vlm.reset(2)
    expected = [c.actions for c in vlm.act(contexts)]
    vlm.save(tmp_path / "vlm")
    assert [c.actions for c in VLMPolicy.load(tmp_path / "vlm", device="cpu").act(contexts)] == expected


def test_vision_init_errors_name_the_option(tmp_path, policy):
    with pytest.raises(ValueError, match="vision_init='encoder'"):
        VLMPolicy(corpus=INSTRUCTIONS, vision_init="encoder", **TINY)
    with pytest.raises(ValueError, match="vision_init"):
        VLMPolicy(corpus=INSTRUCTIONS, vision_init=str(tmp_path / "missing"), **TINY)
    policy.save(tmp_path / "llava")  # a LLaVA checkpoint is no CLIP/SigLIP tower
    with pytest.raises(ValueError, match="CLIP|clip"):
        VLMPolicy(corpus=INSTRUCTIONS, vision_init=str(tmp_path / "llava"), **TINY)


def test_clear_errors():
    with pytest.raises(ValueError, match="corpus"):
        VLMPolicy(device="cpu")
    with pytest.raises(ValueError, match="vocabulary"):
        VLMPolicy(corpus=INSTRUCTIONS, vocabulary="emoji", **TINY)
    with pytest.raises(ValueError, match="dtype"):
        VLMPolicy(corpus=INSTRUCTIONS, dtype="int8", **TINY)


def test_greedy_equals_token_by_token_decoding_without_cache(policy):
    """Skipping forced tokens and batching them through the KV cache changes no answer."""

    contexts = batch([0, 5, 2], seed=11)
    policy.reset(3)
    fast = [c.actions for c in policy.act(contexts)]
    policy.reset(3)
    tokens = policy._cached_tokens(contexts)
    for c, frame_tokens, actions in zip(contexts, tokens, fast):
        ids = policy.prompt.prompt(c.episode.instruction.instruction_text,
                                   [len(t) for t in frame_tokens[: len(c.memory)]],
                                   [len(t) for t in frame_tokens[len(c.memory):]])
        node, answer = 0, []
        while not policy.trie.is_leaf(node):
            full = torch.tensor([ids + answer])
            embeds = policy._inputs(full, torch.cat(frame_tokens))
            with torch.no_grad():
                logits = policy.model(inputs_embeds=embeds).logits[0, -1]
            allowed = policy.trie.allowed(node)
            token = allowed[int(logits[allowed].argmax())]
            answer.append(token)
            node = policy.trie.step(node, token)
        assert parse_actions(policy.prompt.decode(answer), policy.prompt.vocabulary).actions == actions


@pytest.mark.parametrize("position", ["before", "after"])
def test_instruction_loss_trains_on_the_instruction_and_scores_only_answers(position):
    aux = VLMPolicy(corpus=INSTRUCTIONS, vocabulary="symbols", instruction_loss=0.5, instruction_position=position, **TINY)
    history = frames(5, 6)
    sample = TrainingSample(INSTRUCTIONS[1], np.stack([f.rgb for f in history[:2]]),
                            np.stack([f.rgb for f in history[2:]]), [Action.TURN_RIGHT, Action.STOP])
    batch_ = aux.collate([sample])
    start, end = aux.prompt.instruction_span(INSTRUCTIONS[1], len(batch_["labels"][0]) - 3)
    assert batch_["input_ids"][0, start:end].tolist() == aux.prompt._ids(INSTRUCTIONS[1])
    labelled = (batch_["labels"][0] != -100).nonzero().flatten().tolist()
    assert labelled == [*range(start, end), *range(len(batch_["labels"][0]) - 3, len(batch_["labels"][0]))]
    aux.model.train()
    with torch.no_grad():
        train_loss = float(aux.loss(batch_)[0])
    aux.model.eval()
    with torch.no_grad():
        eval_loss = float(aux.loss(batch_)[0])
        aux.options["instruction_loss"] = 0.0
        answers_only = float(aux.loss(aux.collate([sample]))[0])
    assert eval_loss == pytest.approx(answers_only, rel=1e-6) and train_loss != pytest.approx(eval_loss, rel=1e-4)
    with pytest.raises(ValueError, match="instruction_loss"):
        VLMPolicy(corpus=INSTRUCTIONS, instruction_loss=-1, **TINY)


def test_long_instructions_are_cut_with_a_warning():
    sym = VLMPolicy(corpus=INSTRUCTIONS, max_instruction_tokens=5, **TINY)
    long = " ".join(INSTRUCTIONS * 20)
    with pytest.warns(UserWarning, match=r"cut to its first 5 \(policy.max_instruction_tokens\)"):
        ids = sym.prompt.prompt(long, [], [16])
    start, end = sym.prompt.instruction_span(INSTRUCTIONS[0], len(ids))
    assert end - start == 5 and len(ids) < len(sym.prompt._ids(long))
    with pytest.raises(ValueError, match="max_instruction_tokens=0"):
        VLMPolicy(corpus=INSTRUCTIONS, max_instruction_tokens=0, **TINY)


def test_cache_forgets_frames_the_loop_no_longer_holds(policy):
    """Issue 14 item 4: with a bounded memory the loop passes held_frames; the cache follows it."""
    ep, history = episode("held", INSTRUCTIONS[0]), frames(7, 40)
    for t in range(8, 40, 4):
        held = frozenset({t - 8, *range(t - 3, t + 1)})
        ctx = dataclasses.replace(context(ep, history[: t + 1], [t - 8]), held_frames=held)
        policy.act([ctx])
        assert {k[1] for k in policy.frame_cache.tokens if k[0] == "held"} <= held
    policy.end_episode("held")


def test_the_instruction_can_sit_after_the_visual_context():
    after = VLMPolicy(corpus=INSTRUCTIONS, instruction_position="after", **TINY)
    ids = after.prompt.prompt(INSTRUCTIONS[0], [4], [16], history=[1, 2])
    instruction = after.prompt._ids(INSTRUCTIONS[0])
    tail = after.prompt._pieces["tail"]
    assert ids[len(ids) - len(tail) - len(instruction): len(ids) - len(tail)] == instruction
    assert max(i for i, t in enumerate(ids) if t == after.prompt.image_id) < len(ids) - len(tail) - len(instruction)
    with pytest.raises(ValueError, match="instruction_position='middle'; valid: before, after"):
        VLMPolicy(corpus=INSTRUCTIONS, instruction_position="middle", **TINY)
