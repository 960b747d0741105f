"""The one loop with real parts at smoke scale: houses simulator, expert, memory, demos, eval."""

from pathlib import Path

import numpy as np
import pytest
import torch

from decovln.core.actions import ActionChunk
from decovln.core.interfaces import MEMORY, POLICIES, Policy
from decovln.core.metrics import MetricsWriter, read_metrics
from decovln.core.rollout import RolloutHook, rollout
from decovln.pipeline.graph import sft
from decovln.pipeline.graph.demos import (
    ChunkSamples,
    EpisodeSamples,
    EpisodeStore,
    SequenceSamples,
    cached_frame_features,
    inflection_weights,
)
from decovln.pipeline.graph.demos import artifact as demos_artifact
from decovln.pipeline.graph.episodes import for_split as episodes_for
from decovln.pipeline.graph.eval import evaluate, merge_shards
from decovln.pipeline.graph.eval import rollout_job as evaluation_job
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.parallel import run_rollouts
from decovln.pipeline.tasks import RunContext
from decovln.plugins.policies.forward import ForwardPolicy
from tests.conftest import compose_config


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("loop_runs")


def setup(runs: Path, *overrides: str):
    cfg = compose_config(["scale=smoke", "logger=none", "eval.num_workers=1", "collect.num_workers=1", *overrides],
                         runs_dir=runs)
    ctx = RunContext(runs / "run", Path(cfg.paths.cache), NoLogger())
    return cfg, ctx


class Abort(RolloutHook):
    """Abort every episode after 5 decisions; counts what it saw."""

    def __init__(self):
        self.decisions, self.ended = 0, []

    def on_decision(self, slot, state, sim):
        self.decisions += 1
        return state.t < 5

    def on_end(self, slot, state, result, sim):
        self.ended.append(result)


def test_expert_rollout_succeeds_and_hooks_abort(runs):
    cfg, ctx = setup(runs, "policy=expert", "memory=uniform")
    episodes = episodes_for(cfg, ctx, "val_unseen")
    results = run_rollouts(evaluation_job(cfg, ctx), episodes, num_workers=1)
    assert [r.episode_id for r in results] == [e.episode_id for e in episodes]
    assert all(r.metrics["sr"] == 1.0 and r.metrics["ndtw"] > 0.8 for r in results)
    assert all(r.actions[-1] == 0 and r.decisions == len(r.actions) for r in results)

    parts = evaluation_job(cfg, ctx).build()
    hook = Abort()

    aborted = rollout(parts.sims, episodes, parts.policy, parts.make_memory, parts.encoder, parts.expert,
                      hooks=[hook], per_step=True)
    assert all(r.aborted and len(r.actions) == 5 for r in aborted)
    assert len(hook.ended) == len(episodes)


def test_demos_stream_chunk_samples(runs):
    cfg, ctx = setup(runs, "memory=amr")
    store = EpisodeStore(demos_artifact(cfg, ctx))
    assert len(store) >= 1
    episode = store.load(0)
    assert isinstance(episode.rgb, np.memmap) and episode.rgb.shape[0] == len(episode.actions) + 1
    assert episode.embeddings.shape[0] == episode.rgb.shape[0]
    samples = ChunkSamples(store, lambda: MEMORY.build(dict(cfg.memory)))
    first = [(samples[i], samples.index[i]) for i in range(len(samples)) if samples.index[i].episode == 0]
    assert [s.t for s, _ in first] == list(range(0, len(episode.actions), 4))
    for s, where in first:
        assert len(s.target) == min(4, len(episode.actions) - s.t) and s.recent_rgb.shape[0] == min(4, s.t + 1)
        assert len(s.memory_rgb) == len(where.memory) <= cfg.memory.k
        assert all(i <= s.t - 4 for i in where.memory)
    assert first[-1][0].target[-1] == 0  # the last chunk ends with the expert's STOP
    assert all(s.target_weights is None for s, _ in first)
    weighted = ChunkSamples(store, lambda: MEMORY.build(dict(cfg.memory)), inflection_weight=3.0)
    for i, (s, _) in enumerate(first):
        w = weighted[i].target_weights
        assert len(w) == len(s.target) and set(w.tolist()) <= {1.0, 3.0}
        assert w[-1] == 3.0 or s.target[-1] != 0  # STOP always follows a move


def test_inflection_weights_mark_changed_actions():
    actions = [2, 2, 1, 1, 1, 3, 1, 0]
    assert inflection_weights(actions, 0, 4, 3.2).tolist() == pytest.approx([3.2, 1.0, 3.2, 1.0])
    assert inflection_weights(actions, 4, 4, 2.0).tolist() == [1.0, 2.0, 2.0, 2.0]
    assert inflection_weights(actions, 6, 4, 2.0).tolist() == [2.0, 2.0]  # chunk cut at the episode end
    with pytest.raises(ValueError, match="inflection_weight"):
        ChunkSamples(EpisodeStore.__new__(EpisodeStore), lambda: None, inflection_weight=0)


@pytest.mark.parametrize("policy", ["random", "forward"])
def test_eval_writes_valid_metrics(runs, policy):
    cfg, ctx = setup(runs, f"policy={policy}", "memory=recent", "eval.maps=1")
    summary = evaluate(cfg, ctx)
    assert 0.0 <= summary["sr"]["mean"] <= 1.0 and np.isfinite(summary["ne"]["mean"])
    assert any((ctx.run_dir / "episodes").glob("*.png")) and any((ctx.run_dir / "episodes").glob("*.mp4"))


def test_eval_records_name_their_house_and_a_subset_spans_every_house(runs):
    cfg, ctx = setup(runs, "policy=forward", "memory=recent", "eval.maps=0", "eval.num_episodes=3")
    split = episodes_for(cfg, ctx, "val_unseen")
    houses = list(dict.fromkeys(e.scene_id for e in split))
    assert len(houses) >= 2 and split[1].scene_id == split[0].scene_id  # the split holds a house's episodes together
    records = evaluate(cfg, ctx)["records"]
    assert [r["scene_id"] for r in records[: len(houses)]] == houses  # round robin: one episode of each house first
    by_id = {e.episode_id: e.scene_id for e in split}
    assert all(r["scene_id"] == by_id[r["episode_id"]] for r in records) and len(records) == 3


def test_eval_video_option_is_checked(runs):
    from decovln.pipeline.checks import check_config

    with pytest.raises(ValueError, match="eval.video='avi'; valid: mp4, gif, null"):
        cfg, _ = setup(runs, "policy=forward", "memory=recent", "eval.video=avi")
        check_config(cfg)


def test_sharded_eval_merges_exactly(runs):
    summaries = []
    for i in range(2):
        cfg, ctx = setup(runs, "policy=forward", "memory=recent", f"eval.shard={i}/2", "eval.maps=0")
        summaries.append(evaluate(cfg, ctx))
    assert "shard" in summaries[0] and "sr" in summaries[1]
    folder = summaries[0]["shard"].parent
    expected = [e.episode_id for e in episodes_for(cfg, ctx, "val_unseen")]
    records = merge_shards(folder, 2, expected)
    assert [r["episode_id"] for r in records] == expected
    shard0 = read_metrics(folder / "shard-0-of-2.jsonl")
    (folder / "shard-1-of-2.jsonl").write_text("".join(__import__("json").dumps(r) + "\n" for r in shard0))
    with pytest.raises(ValueError, match="overlap"):
        merge_shards(folder, 2, expected)


def test_bad_shard_is_named(runs):
    cfg, ctx = setup(runs, "policy=forward", "eval.shard=3/2")
    with pytest.raises(ValueError, match="eval.shard"):
        evaluate(cfg, ctx)


@pytest.mark.slow
def test_vlm_encodes_each_frame_once_across_desynchronised_slots(runs):
    """Episodes end at different times, so slots decide at different steps; no frame is re-encoded."""

    cfg, ctx = setup(runs, "policy=random", "memory=uniform", "simulator.max_steps=24")
    episodes = episodes_for(cfg, ctx, "val_unseen") + episodes_for(cfg, ctx, "val_seen")
    parts = evaluation_job(cfg, ctx).build()
    vlm = compose_config(["scale=smoke", "policy=vlm", "policy.vision_init=null"]).policy
    policy = POLICIES.build(vlm, corpus=[e.instruction.instruction_text for e in episodes])
    class EndFirstEarly(RolloutHook):
        def on_decision(self, slot, state, sim):
            return not (state.episode.episode_id == episodes[0].episode_id and state.t >= 5)

    results = rollout(parts.sims[:2], episodes, policy, parts.make_memory, parts.encoder, hooks=[EndFirstEarly()])
    assert len({len(r.actions) for r in results}) > 1  # the slots did fall out of step
    assert policy.frames_encoded <= sum(len(r.actions) + 1 for r in results)
    assert policy.frame_cache.tokens == {}  # every finished episode was evicted


def test_perturbed_demos_record_labels_and_train_only_on_expert_steps(runs):
    cfg, ctx = setup(runs, "memory=uniform", "collect.noise=0.3", "collect.noise_length=2")
    store = EpisodeStore(demos_artifact(cfg, ctx))
    episodes = [store.load(i) for i in range(len(store))]
    assert all(e.labels is not None and len(e.labels) == len(e.actions) for e in episodes)
    perturbed = sum(int((np.asarray(e.actions) != np.asarray(e.labels)).sum()) for e in episodes)
    assert perturbed > 0  # the expert executed random moves, and its labels say where
    samples = ChunkSamples(store, lambda: MEMORY.build(dict(cfg.memory)), stride=1)
    assert len(samples) > len(store)
    for i in range(len(samples)):
        item = samples.index[i]
        e = episodes[item.episode]
        window = slice(item.t, item.t + 4)
        assert (np.asarray(e.actions[window]) == np.asarray(e.labels[window])).all()
        sample = samples[i]
        assert list(sample.target) == [int(a) for a in e.actions[window]]
        assert sample.history == tuple(int(a) for a in e.actions[: item.t])  # perturbations stay in the history


def test_packed_sequences_hold_exactly_the_stride_1_chunk_samples(runs):
    cfg, ctx = setup(runs, "memory=amr", "collect.noise=0.3", "collect.noise_length=2")
    store = EpisodeStore(demos_artifact(cfg, ctx))
    make = lambda: MEMORY.build(dict(cfg.memory))  # noqa: E731
    chunks = ChunkSamples(store, make, stride=1, inflection_weight=2.0)
    sequences = SequenceSamples(store, make, inflection_weight=2.0)
    expected = {}
    for i in range(len(chunks)):
        s = chunks[i]
        expected.setdefault(chunks.index[i].episode, []).append(
            (s.t, list(s.target), chunks.index[i].memory, s.target_weights.tolist()))
    assert [x.episode for x in sequences.index] == sorted(expected)
    for i in range(len(sequences)):
        seq, e = sequences[i], sequences.index[i].episode
        got = [(d.t, list(d.target), d.memory, d.target_weights.tolist()) for d in seq.decisions]
        assert got == expected[e]  # same labels, same expert-only steps, same memory selections
        episode = store.load(e)
        assert seq.history == tuple(int(a) for a in episode.actions[: got[-1][0]])
        assert len(seq.rgb) == got[-1][0] + 1 and seq.features is None
        assert sequences.decisions(i) == [tuple(t) for _, t, _, _ in got]


def test_replayed_samples_are_kept_for_the_next_stage_that_replays_the_same_demos(runs):
    cfg, ctx = setup(runs, "memory=amr")
    store_dir = demos_artifact(cfg, ctx)
    samples = sft.chunk_samples(cfg, ctx, store_dir)
    assert sft.chunk_samples(cfg, ctx, store_dir) is samples  # the row's ECF replays nothing again
    for other in ("memory=uniform", "memory.k=3", "sft.sample_stride=2"):
        changed, _ = setup(runs, "memory=amr", other)
        assert sft.chunk_samples(changed, ctx, store_dir) is not samples, other


def test_episode_samples_label_every_expert_step(runs):
    cfg, ctx = setup(runs, "memory=uniform", "collect.noise=0.3", "collect.noise_length=2")
    store = EpisodeStore(demos_artifact(cfg, ctx))
    features = [np.arange(len(store.load(e).rgb), dtype=np.float32)[:, None] for e in range(len(store))]
    samples = EpisodeSamples(store, features.__getitem__)
    assert len(samples) == len(store)
    for i in range(len(samples)):
        e, sample = store.load(samples.index[i].episode), samples[i]
        asked = np.asarray(e.labels) >= 0
        assert len(sample.target) == len(e.actions) == len(sample.history) and len(sample.recent_features) == len(e.rgb)
        assert sample.target_weights.tolist() == asked.astype(float).tolist()
        assert [int(a) for a in np.asarray(sample.target)[asked]] == [int(a) for a in np.asarray(e.labels)[asked]]
        assert samples.decisions(i) == [(a,) for a in samples.target(i)] and len(samples.decisions(i)) == asked.sum()


def test_step_limit_ends_episodes_and_says_so(runs):

    cfg, ctx = setup(runs, "policy=forward", "memory=uniform")
    episodes = episodes_for(cfg, ctx, "val_unseen")
    parts = evaluation_job(cfg, ctx).build()
    results = rollout(parts.sims, episodes, parts.policy, parts.make_memory, parts.encoder, step_limit=7)
    assert all(len(r.actions) == 7 and r.ended_by == "limit" and r.record()["ended_by"] == "limit" for r in results)
    expert_cfg, _ = setup(runs, "policy=expert", "memory=uniform")
    parts = evaluation_job(expert_cfg, ctx).build()
    done = rollout(parts.sims, episodes, parts.policy, parts.make_memory, parts.encoder, parts.expert)
    assert all(r.ended_by == "stop" for r in done)


def test_eval_step_limit_follows_the_longest_expert_path(runs):
    from decovln.pipeline.graph.episodes import step_limit

    cfg, ctx = setup(runs, "policy=forward", "eval.step_limit_factor=2")
    episodes = episodes_for(cfg, ctx, "val_unseen")
    assert step_limit(cfg, episodes) == 2 * max(len(e.info["gt_locations"]) for e in episodes)
    summary = evaluate(cfg, ctx)
    assert summary["ended_by_limit"]["mean"] + summary["ended_by_stop"]["mean"] == pytest.approx(1.0)
    off, _ = setup(runs, "eval.step_limit_factor=null")
    assert step_limit(off, episodes) is None


class Override(RolloutHook):
    """Makes the agent turn left at every even step."""

    def on_decision(self, slot, state, sim):
        if state.t % 2 == 0:
            state.override = 2
        return True


class Recording(Policy):
    """Answers every decision with ``chunk`` and records the step ``t`` it was asked at."""

    def __init__(self, chunk: tuple[int, ...], every_frame: bool = False):
        self.chunk, self.sees_every_frame, self.asked = ActionChunk(chunk), every_frame, []

    def act(self, contexts):
        self.asked.extend(c.t for c in contexts)
        return [self.chunk for _ in contexts]


def one_rollout(runs: Path, policy: Policy, **options):
    """The first val_unseen episode rolled out with ``policy`` and recent-frame memory."""
    cfg, ctx = setup(runs, "policy=forward", "memory=recent")
    parts = evaluation_job(cfg, ctx).build()
    (result,) = rollout(parts.sims[:1], episodes_for(cfg, ctx, "val_unseen")[:1], policy, parts.make_memory,
                        **options)
    return result


@pytest.mark.parametrize("every_frame", [False, True])
def test_an_overridden_step_asks_the_policy_only_if_it_sees_every_frame(runs, every_frame):
    policy = Recording((1, 1, 1, 1), every_frame)
    result = one_rollout(runs, policy, hooks=[Override()], per_step=True, step_limit=12)
    assert result.actions == [2, 1] * 6  # each override drops the rest of the policy's chunk
    assert policy.asked == (list(range(12)) if every_frame else list(range(1, 12, 2)))


@pytest.mark.parametrize(("action_steps", "asked", "actions"), [
    (None, [0, 4, 8], [2, 1, 1, 3] * 3), (1, list(range(12)), [2] * 12), (3, [0, 3, 6, 9], [2, 1, 1] * 4)])
def test_action_steps_execute_a_prefix_of_each_chunk_then_decide_again(runs, action_steps, asked, actions):
    policy = Recording((2, 1, 1, 3))
    result = one_rollout(runs, policy, step_limit=12, action_steps=action_steps)
    assert policy.asked == asked and result.decisions == len(asked) and result.actions == actions


def test_bad_action_steps_are_named(runs):
    cfg, ctx = setup(runs, "policy=forward", "eval.action_steps=0")
    with pytest.raises(ValueError, match="eval.action_steps=0"):
        evaluate(cfg, ctx)


class Killed(Exception):
    pass


@POLICIES.register("forward_killed_once")
class KilledOnce(ForwardPolicy):
    """``forward``, but the first run dies when it reaches ``kill_at``; records the episodes it saw."""

    kill_at: str | None = None
    seen: list[str] = []

    def act(self, contexts):
        for c in contexts:
            if c.episode.episode_id == KilledOnce.kill_at:
                KilledOnce.kill_at = None
                raise Killed(c.episode.episode_id)
            if c.t == 0:
                KilledOnce.seen.append(c.episode.episode_id)
        return super().act(contexts)


def test_a_killed_evaluation_resumes_from_the_episodes_it_finished(runs):
    """Issue 14 item 8: records are appended as episodes finish, and a rerun runs only the rest."""
    cfg, ctx = setup(runs, "policy=forward", "memory=recent", "eval.num_envs=1", "eval.maps=0", "policy.stop_after=8")
    cfg.policy.name = "forward_killed_once"
    ids = [e.episode_id for e in episodes_for(cfg, ctx, cfg.eval.split)]
    KilledOnce.kill_at, KilledOnce.seen = ids[2], []
    with pytest.raises(Killed):
        evaluate(cfg, ctx)
    [partial] = [p for p in (ctx.cache_dir / "eval").glob("*/shard-0-of-1.jsonl.partial") if p.stat().st_size]
    assert [r["episode_id"] for r in read_metrics(partial)] == ids[:2]  # written as they finished
    with partial.open("a") as f:
        f.write('{"episode_id": "cut sh')  # the kill came mid-line
    KilledOnce.seen = []
    summary = evaluate(cfg, ctx)
    assert KilledOnce.seen == ids[2:]  # only what was missing ran
    assert [r["episode_id"] for r in summary["records"]] == ids


def test_a_metrics_file_cut_mid_line_resumes_without_the_cut_line(tmp_path):
    path = tmp_path / "m.jsonl"
    path.write_text('{"episode_id": "a", "sr": 1}\n{"episode_id": "b", "s')
    with MetricsWriter(path) as writer:
        assert writer.ids == {"a"}
        writer.write("b", {"sr": 0})
    assert [r["episode_id"] for r in read_metrics(path)] == ["a", "b"]


def test_a_stores_frame_features_are_computed_once_per_frozen_tower(runs, tmp_path):
    cfg, ctx = setup(runs, "memory=uniform")
    store = EpisodeStore(demos_artifact(cfg, ctx))
    vlm = compose_config(["scale=smoke", "policy=vlm", "policy.vision_init=null", "policy.pretrained=null"]).policy
    first = POLICIES.build(vlm, corpus=["go to the kitchen"])
    features = cached_frame_features(first, store)
    frames = sum(len(store.load(e).rgb) for e in range(len(store)))
    assert first.frames_encoded == frames + 1  # every frame once, and the probe
    first.save(tmp_path / "policy")
    same = type(first).load(tmp_path / "policy")  # the tower of `first`, as the ECF stage loads it
    assert cached_frame_features(same, store) is features and same.frames_encoded == 1
    with torch.no_grad():
        next(same.model.model.vision_tower.parameters()).add_(0.1)
    again = cached_frame_features(same, store)
    assert again is not features and same.frames_encoded == frames + 2
    assert not np.array_equal(again(0), features(0))


class SeeingForward(ForwardPolicy):
    """``forward`` told it reads its frames: the loop renders, encodes and remembers for it."""

    blind = False

    def __init__(self):
        super().__init__()
        self.frames: list[float] = []

    def act(self, contexts):
        self.frames += [float(ctx.recent[-1].rgb.mean()) for ctx in contexts]
        return super().act(contexts)


def test_a_blind_policy_renders_encodes_and_remembers_nothing_but_its_kept_episodes(runs):
    cfg, ctx = setup(runs, "policy=forward", "memory=amr", "simulator.max_steps=40")
    episodes = episodes_for(cfg, ctx, "val_unseen")[:3]
    parts = evaluation_job(cfg, ctx).build()
    renders = []
    for sim in parts.sims:
        real = sim.renderer.render
        sim.renderer.render = lambda *a, _real=real, **k: renders.append(1) or _real(*a, **k)
    seeing = SeeingForward()
    seen = rollout(parts.sims, episodes, seeing, parts.make_memory, parts.encoder)
    rendered_seeing, renders[:] = len(renders), []
    kept = episodes[0].episode_id
    blind = rollout(parts.sims, episodes, ForwardPolicy(), parts.make_memory, parts.encoder,
                    keep_frames=lambda e: e.episode_id == kept)
    by_id = {r.episode_id: r for r in blind}
    assert [(r.actions, r.metrics) for r in sorted(seen, key=lambda r: r.episode_id)] == \
        [(r.actions, r.metrics) for r in sorted(blind, key=lambda r: r.episode_id)]
    assert len(renders) == len(by_id[kept].actions) + 1 < rendered_seeing  # only the kept episode rendered
    assert by_id[kept].frames is not None and any(f.any() for f in by_id[kept].frames)
    assert max(seeing.frames) > 0  # (the seeing run's frames were rendered)
    assert all(r.select_s == 0 for r in blind if r.episode_id != kept) and all(r.select_s > 0 for r in seen)


class Memories(RolloutHook):
    """Records whole episodes (as the demo writer does); notes whether each had a memory and embeddings."""

    needs_all_frames = True

    def __init__(self):
        self.had_memory, self.embedded = [], []

    def on_end(self, slot, state, result, sim):
        self.had_memory.append(state.memory is not None)
        self.embedded.append(all(f.embedding is not None for f in state.history.all()))


class ReadsMemory(Memories):
    needs_memory = True


class OnlyReadsMemory(RolloutHook):
    """Reads the memory, records no frame."""

    needs_memory = True

    def __init__(self):
        self.selected = []

    def on_end(self, slot, state, result, sim):
        self.selected.append(state.memory is not None and bool(state.memory.select().indices))


def test_a_blind_policy_recorded_by_a_hook_is_encoded_but_gets_a_memory_only_for_a_hook_that_reads_it(runs):
    cfg, ctx = setup(runs, "policy=forward", "memory=amr", "simulator.max_steps=20")
    episodes = episodes_for(cfg, ctx, "val_unseen")[:2]
    parts = evaluation_job(cfg, ctx).build()
    for hook, memory in ((Memories(), False), (ReadsMemory(), True)):
        rollout(parts.sims, episodes, ForwardPolicy(), parts.make_memory, parts.encoder, hooks=[hook])
        assert hook.had_memory == [memory] * len(episodes) and all(hook.embedded)
    reader = OnlyReadsMemory()
    rollout(parts.sims, episodes, ForwardPolicy(), parts.make_memory, parts.encoder, hooks=[reader])
    assert reader.selected == [True] * len(episodes)  # encoded frames reached the memory

