"""Expert demonstrations on the train split, with DART-style noisy steps (``task=collect``): the
recorded episodes on disk and the chunk-boundary training samples drawn from them.

One episode is one folder of ``.npy`` arrays (memory-mapped when read, so a 2-core machine streams
them without loading the set) plus ``meta.json``:

* ``rgb`` uint8 ``[T+1, H, W, 3]``, ``depth`` float16 ``[T+1, H, W, 1]``, ``poses`` float32
  ``[T+1, 3]`` (x, y, heading): frame ``t`` is what the agent saw before action ``t``;
* ``actions`` int8 ``[T]``; ``embeddings`` float16 ``[T+1, d]`` (encoder output, once per frame);
  ``depth_estimates`` float16 ``[T+1, g, g]`` (the encoder's depth from RGB, where it estimates one);
* ``labels`` int8 ``[T]`` (when the policy was the expert): the expert's action at each state, -1
  where it was not asked (inside a perturbation, see the ``expert`` policy's ``noise``).

Training samples sit every ``stride`` steps ``t = 0, s, 2s, ...`` (``stride`` 4: the chunk boundaries
the loop decides at): the target is ``actions[t:t+4]``, the history the actions before ``t``, the
recent frames ``t-3..t`` and the memory the strategy's selection at that moment, replayed over the
stored frames exactly as the rollout loop feeds them. With labels, only steps whose next actions
are all the expert's own are targets; perturbed steps stay in the history and the frames.

Recurrent policies (``trains_on = "episodes"``) train on ``EpisodeSamples`` instead: one sample per
episode, a target at every step. Stream-packed policies (``trains_on = "sequences"``) train on
``SequenceSamples``: one ``EpisodeSequence`` per episode holding every decision of ``ChunkSamples``
at stride 1 (same targets, same memory selections), so one pass over an episode supervises all of them.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig
from torch.utils.data import Dataset

from decovln.core.actions import CHUNK_SIZE, Action
from decovln.core.atomic import TMP_INFIX, owner_tag
from decovln.core.entries import COMPLETE_MARKER
from decovln.core.expert_policy import ExpertPolicy
from decovln.core.interfaces import RECENT_FRAMES, MemoryStrategy, TrainablePolicy
from decovln.core.progress import track
from decovln.core.rollout import EpisodeResult, RolloutHook, SlotState
from decovln.core.types import Decision, EpisodeSequence, FrameRecord, TrainingSample
from decovln.pipeline.builders import rollout_parts
from decovln.pipeline.cache import artifact_path, build_once, building, load_error
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph import encoder, episodes
from decovln.pipeline.parallel import RolloutJob, run_rollouts
from decovln.pipeline.tasks import RunContext

FORMAT = 2  # 2: demos also store the encoder's depth estimates


@dataclass
class RecordedEpisode:
    episode_id: str
    instruction: str
    rgb: np.ndarray
    depth: np.ndarray | None
    poses: np.ndarray
    actions: np.ndarray
    embeddings: np.ndarray | None
    meta: dict[str, Any]
    labels: np.ndarray | None = None
    depth_estimates: np.ndarray | None = None

    def frame(self, t: int) -> FrameRecord:
        def at(array: np.ndarray | None) -> np.ndarray | None:
            return None if array is None else np.asarray(array[t], dtype=np.float32)

        return FrameRecord(t=t, rgb=self.rgb[t], depth=at(self.depth), pose=tuple(map(float, self.poses[t])),
                           embedding=at(self.embeddings), depth_estimate=at(self.depth_estimates))

    def frames(self) -> list[FrameRecord]:
        """Every stored frame as the loop saw it (``T+1`` records)."""
        return [self.frame(t) for t in range(len(self.rgb))]


def episode_folder_name(episode_id: str) -> str:
    """A file-system-safe folder name for an episode id (ids may contain slashes)."""
    return episode_id.replace("/", "__")


def write_episode(root: str | os.PathLike, state: SlotState, result: EpisodeResult) -> Path:
    """Write one finished episode atomically (temp folder, then rename)."""
    final = Path(root) / episode_folder_name(state.episode.episode_id)
    tmp = final.with_name(f".{final.name}{TMP_INFIX}{owner_tag()}-episode")
    tmp.mkdir(parents=True, exist_ok=True)
    history = state.history.all()
    np.save(tmp / "rgb.npy", np.stack([r.rgb for r in history]))
    if history[0].depth is not None:
        np.save(tmp / "depth.npy", np.stack([r.depth for r in history]).astype(np.float16))
    np.save(tmp / "poses.npy", np.array([r.pose for r in history], dtype=np.float32))
    np.save(tmp / "actions.npy", np.array(state.actions, dtype=np.int8))
    if any(label >= 0 for label in state.labels):
        np.save(tmp / "labels.npy", np.array(state.labels, dtype=np.int8))
    if history[0].embedding is not None:
        np.save(tmp / "embeddings.npy", np.stack([np.asarray(r.embedding) for r in history]).astype(np.float16))
    if history[0].depth_estimate is not None:
        np.save(tmp / "depth_estimates.npy", np.stack([r.depth_estimate for r in history]).astype(np.float16))
    meta = {
        "episode_id": state.episode.episode_id,
        "scene_id": state.episode.scene_id,
        "instruction": state.episode.instruction.instruction_text,
        "metrics": result.metrics,
        "aborted": result.aborted,
    }
    (tmp / "meta.json").write_text(json.dumps(meta))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


class EpisodeWriter(RolloutHook):
    """Rollout hook that records every finished episode (optionally only successful ones)."""

    needs_all_frames = True

    def __init__(self, root: str | os.PathLike, only_successful: bool = False) -> None:
        self.root = Path(root)
        self.only_successful = only_successful

    def on_end(self, slot, state, result, sim) -> None:
        if not self.only_successful or result.metrics["sr"] > 0:
            write_episode(self.root, state, result)


class EpisodeStore:
    """Reads recorded episodes from a folder (memory-mapped)."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"no recorded episodes at {self.root}")
        self.folders = sorted(p for p in self.root.iterdir() if (p / "meta.json").is_file())

    def __len__(self) -> int:
        return len(self.folders)

    def load(self, index: int) -> RecordedEpisode:
        folder = self.folders[index]
        meta = json.loads((folder / "meta.json").read_text())

        def array(name: str) -> np.ndarray | None:
            path = folder / f"{name}.npy"
            if not path.exists():
                return None
            try:
                return np.load(path, mmap_mode="r")
            except (OSError, ValueError) as exc:  # e.g. a truncated array: "mmap length is greater than file size"
                raise load_error(path, exc, f"delete the cache entry {self.root} to record it again") from None

        return RecordedEpisode(
            episode_id=meta["episode_id"],
            instruction=meta["instruction"],
            rgb=array("rgb"),
            depth=array("depth"),
            poses=array("poses"),
            actions=array("actions"),
            embeddings=array("embeddings"),
            meta=meta,
            labels=array("labels"),
            depth_estimates=array("depth_estimates"),
        )


@dataclass
class SampleIndex:
    """Where one training sample comes from: episode, boundary step and the memory selection."""

    episode: int
    t: int
    memory: list[int]
    token_mask: np.ndarray | None


def replay_selections(
    episode: RecordedEpisode,
    make_memory: Callable[[], MemoryStrategy],
    instruction_embedding: torch.Tensor | None,
    steps: Sequence[int],
) -> dict[int, tuple[list[int], np.ndarray | None]]:
    """Feed the stored frames to a fresh memory strategy and take its selection at ``steps``
    (``MemoryStrategy.replay``)."""
    memory = make_memory()
    memory.reset(instruction_embedding)
    frames = [episode.frame(t) for t in range(max(steps) + 1)]
    return {t: (list(selection.indices), selection.token_mask) for t, selection in sorted(memory.replay(frames, steps).items())}


def inflection_weights(actions: Sequence[int], t: int, count: int, weight: float) -> np.ndarray:
    """Loss weights of ``actions[t : t + count]``: ``weight`` where the action differs from the one
    before it (the first action of an episode counts as changed), 1 elsewhere. VLN-CE's inflection
    weighting, against imitation collapsing onto the majority action ("forward")."""
    steps = np.arange(t, min(t + count, len(actions)))
    changed = np.array([s == 0 or actions[s] != actions[s - 1] for s in steps], dtype=bool)
    return np.where(changed, weight, 1.0).astype(np.float32)


def expert_steps(episode: RecordedEpisode, stride: int, chunk: int) -> list[int]:
    """Sample steps ``0, stride, ...`` whose next ``chunk`` actions (up to the episode's end) are
    the expert's labels (every step when the episode has no labels)."""
    steps = list(range(0, len(episode.actions), stride))
    if episode.labels is None:
        return steps
    own = np.asarray(episode.actions) == np.asarray(episode.labels)
    return [t for t in steps if own[t: t + chunk].all()]


FrameFeatures = Callable[[int], np.ndarray]
"""Cached per-frame features of the ``e``-th stored episode, ``[T+1, ...]`` (``frame_features``)."""


class StoreMemo:
    """What a process computed from an episode store, kept for the next caller with the same store
    contents and ``key`` (the ``capacity`` most recently used): the main job's VLM rows, its ECF and
    their replayed demos read the same demos through the same frozen tower and memory strategy."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.values: OrderedDict[tuple[str, str], Any] = OrderedDict()

    def get(self, store: EpisodeStore, key: str | None, build: Callable[[], Any]) -> Any:
        """The value kept for ``(store, key)``, else ``build()`` (kept unless ``key`` is ``None``)."""
        if key is None:
            return build()
        memo = (store_identity(store), key)
        if memo in self.values:
            self.values.move_to_end(memo)
            return self.values[memo]
        value = self.values[memo] = build()
        while len(self.values) > self.capacity:
            self.values.popitem(last=False)
        return value


def store_identity(store: EpisodeStore) -> str:
    """The store's folder and contents: each episode's ``meta.json`` by size and modification time
    (a store rebuilt at the same path differs), and the completion marker of the store or of the
    artifact that holds it (checksums of every file)."""
    digest = hashlib.sha256(str(store.root.resolve()).encode())
    for marker in (store.root / COMPLETE_MARKER, store.root.parent / COMPLETE_MARKER):
        if marker.is_file():
            digest.update(marker.read_bytes())
    for folder in store.folders:
        meta = (folder / "meta.json").stat()
        digest.update(f"{folder.name}:{meta.st_size}:{meta.st_mtime_ns}".encode())
    return digest.hexdigest()


FRAME_FEATURES = StoreMemo(capacity=3)  # ECF rounds add stores of their own


def cached_frame_features(policy: TrainablePolicy, store: EpisodeStore) -> FrameFeatures | None:
    """Every stored frame's ``policy.frame_features``, held in memory (``None``: the policy does not
    cache); kept in ``FRAME_FEATURES`` for a policy of the same ``frame_features_key``."""
    if not len(store) or policy.frame_features(store.load(0).frames()[:1]) is None:
        return None
    encoder_key = policy.frame_features_key()
    key = None if encoder_key is None else f"{type(policy).__qualname__}:{encoder_key}"

    def build() -> FrameFeatures:
        arrays = [policy.frame_features(store.load(e).frames()) for e in track(range(len(store)), "frame features", unit="episode")]
        return arrays.__getitem__

    return FRAME_FEATURES.get(store, key, build)


class ChunkSamples(Dataset):
    """Training samples every ``stride`` steps of recorded episodes, for any memory strategy.

    ``inflection_weight`` > 1 gives each sample ``target_weights`` (see ``inflection_weights``).
    ``features`` (cached frame features per episode) replaces the samples' RGB frames by features.
    """

    def __init__(
        self,
        store: EpisodeStore,
        make_memory: Callable[[], MemoryStrategy],
        encode_text: Callable[[str], torch.Tensor] | None = None,
        chunk: int = CHUNK_SIZE,
        inflection_weight: float = 1.0,
        stride: int = CHUNK_SIZE,
        features: FrameFeatures | None = None,
    ) -> None:
        if inflection_weight <= 0:
            raise ValueError(f"inflection_weight={inflection_weight} must be > 0 (1 = unweighted)")
        if stride < 1:
            raise ValueError(f"sample stride={stride} must be >= 1 (4: chunk boundaries only)")
        self.store, self.inflection_weight, self.features = store, float(inflection_weight), features
        self.index: list[SampleIndex] = []
        self.scenes: list[str] = []
        for e in range(len(store)):
            episode = store.load(e)
            self.scenes.append(str(episode.meta.get("scene_id", "")))
            steps = expert_steps(episode, stride, chunk)
            if not steps:
                continue
            text_emb = encode_text(episode.instruction) if encode_text is not None else None
            for t, (memory, mask) in replay_selections(episode, make_memory, text_emb, steps).items():
                self.index.append(SampleIndex(e, t, memory, mask))
        self.chunk = chunk
        self._cache: tuple[int, RecordedEpisode] | None = None

    def __len__(self) -> int:
        return len(self.index)

    def target(self, i: int) -> tuple[Action, ...]:
        """The target of sample ``i`` without loading its frames."""
        item = self.index[i]
        return tuple(Action(int(a)) for a in self._episode(item.episode).actions[item.t: item.t + self.chunk])

    def decisions(self, i: int) -> list[tuple[Action, ...]]:
        """The policy decisions sample ``i`` trains: its one chunk."""
        return [self.target(i)]

    def _episode(self, e: int) -> RecordedEpisode:
        if self._cache is None or self._cache[0] != e:
            self._cache = (e, self.store.load(e))
        return self._cache[1]

    def __getitem__(self, i: int) -> TrainingSample:
        item = self.index[i]
        episode = self._episode(item.episode)
        t = item.t
        recent_steps = slice(max(0, t - RECENT_FRAMES + 1), t + 1)
        memory_features = recent_features = None
        if self.features is not None:
            cached = self.features(item.episode)
            memory_features, recent_features = cached[item.memory], cached[recent_steps]
            memory = recent = np.zeros((0, *episode.rgb.shape[1:]), np.uint8)
        else:
            recent = np.array(episode.rgb[recent_steps])  # copies out of the memory map
            memory = np.array(episode.rgb[item.memory]) if item.memory else np.zeros((0, *recent.shape[1:]), np.uint8)
        actions = np.asarray(episode.actions)
        target = [Action(int(a)) for a in actions[t: t + self.chunk]]
        weights = None
        if self.inflection_weight != 1.0:
            weights = inflection_weights(actions, t, self.chunk, self.inflection_weight)
        return TrainingSample(
            instruction=episode.instruction,
            memory_rgb=memory,
            recent_rgb=recent,
            target=target,
            memory_token_mask=item.token_mask,
            episode_id=episode.episode_id,
            t=t,
            target_weights=weights,
            history=tuple(int(a) for a in actions[:t]),
            memory_features=memory_features,
            recent_features=recent_features,
        )


class EpisodeSamples(Dataset):
    """One training sample per recorded episode, for policies that read a whole episode in order.

    Sample ``e`` has ``t = 0``, ``recent_features`` = the cached features of every frame ``[T+1, ...]``,
    ``history`` = the ``T`` executed actions and ``target`` = the expert's label at each of the ``T``
    steps, with ``target_weights`` 0 where the expert was not asked (inside a perturbation; the
    executed action stands in as the target there) and 1 elsewhere. Attributes shared with
    ``ChunkSamples``: ``index`` (one ``SampleIndex`` per sample), ``scenes``, ``target(i)``.
    """

    def __init__(self, store: EpisodeStore, features: FrameFeatures) -> None:
        self.store, self.features = store, features
        self.index: list[SampleIndex] = []
        self.scenes: list[str] = []
        for e in range(len(store)):
            episode = store.load(e)
            self.scenes.append(str(episode.meta.get("scene_id", "")))
            if len(episode.actions):
                self.index.append(SampleIndex(e, 0, [], None))

    def __len__(self) -> int:
        return len(self.index)

    def _labels(self, episode: RecordedEpisode) -> tuple[np.ndarray, np.ndarray]:
        actions = np.asarray(episode.actions, dtype=np.int64)
        if episode.labels is None:
            return actions, np.ones(len(actions), np.float32)
        labels = np.asarray(episode.labels, dtype=np.int64)
        asked = labels >= 0
        return np.where(asked, labels, actions), asked.astype(np.float32)

    def target(self, i: int) -> tuple[Action, ...]:
        """The expert's labelled actions of sample ``i`` (steps it was not asked left out)."""
        labels, asked = self._labels(self.store.load(self.index[i].episode))
        return tuple(Action(int(a)) for a in labels[asked > 0])

    def decisions(self, i: int) -> list[tuple[Action, ...]]:
        """The policy decisions sample ``i`` trains: one single-action chunk per labelled step."""
        return [(a,) for a in self.target(i)]

    def __getitem__(self, i: int) -> TrainingSample:
        e = self.index[i].episode
        episode = self.store.load(e)
        return episode_sample(episode, *self._labels(episode), self.features(e))


def episode_sample(episode: RecordedEpisode, target: np.ndarray, weights: np.ndarray,
                   features: np.ndarray) -> TrainingSample:
    """A whole-episode sample of the first ``len(target)`` steps of ``episode``: one target and
    weight per step, the executed actions as history, the features of frames ``0..len(target)``."""
    steps = len(target)
    empty = np.zeros((0, *episode.rgb.shape[1:]), np.uint8)
    return TrainingSample(
        instruction=episode.instruction,
        memory_rgb=empty,
        recent_rgb=empty,
        target=[Action(int(a)) for a in target],
        episode_id=episode.episode_id,
        target_weights=weights,
        history=tuple(int(a) for a in episode.actions[:steps]),
        recent_features=features[: steps + 1],
    )


class SequenceSamples(Dataset):
    """One stream-packed ``EpisodeSequence`` per recorded episode: a decision at every step whose
    next ``chunk`` actions are the expert's own (exactly the samples of ``ChunkSamples(stride=1)``:
    same targets, weights and memory selections), the episode's executed actions and its frames
    (``features``: cached per-frame features instead of RGB). Attributes shared with
    ``ChunkSamples``: ``index`` (one ``SampleIndex`` per sample), ``scenes``, ``decisions(i)``."""

    def __init__(
        self,
        store: EpisodeStore,
        make_memory: Callable[[], MemoryStrategy],
        encode_text: Callable[[str], torch.Tensor] | None = None,
        chunk: int = CHUNK_SIZE,
        inflection_weight: float = 1.0,
        features: FrameFeatures | None = None,
    ) -> None:
        if inflection_weight <= 0:
            raise ValueError(f"inflection_weight={inflection_weight} must be > 0 (1 = unweighted)")
        self.store, self.chunk, self.inflection_weight, self.features = store, chunk, float(inflection_weight), features
        self.index: list[SampleIndex] = []
        self.scenes: list[str] = []
        self.selections: list[dict[int, tuple[list[int], np.ndarray | None]]] = []
        self._targets: list[list[tuple[Action, ...]]] = []
        for e in range(len(store)):
            episode = store.load(e)
            self.scenes.append(str(episode.meta.get("scene_id", "")))
            steps = expert_steps(episode, 1, chunk)
            if not steps:
                continue
            text_emb = encode_text(episode.instruction) if encode_text is not None else None
            self.index.append(SampleIndex(e, 0, [], None))
            self.selections.append(replay_selections(episode, make_memory, text_emb, steps))
            actions = np.asarray(episode.actions)
            self._targets.append([tuple(Action(int(a)) for a in actions[t: t + chunk]) for t in sorted(self.selections[-1])])

    def __len__(self) -> int:
        return len(self.index)

    def decisions(self, i: int) -> list[tuple[Action, ...]]:
        """The targets of sample ``i``'s decisions, in step order (kept from the replay: the
        statistics and the majority baseline read every sample's)."""
        return self._targets[i]

    def __getitem__(self, i: int) -> EpisodeSequence:
        e = self.index[i].episode
        episode = self.store.load(e)
        actions = np.asarray(episode.actions)
        decisions = []
        for (t, (memory, mask)), target in zip(sorted(self.selections[i].items()), self._targets[i]):
            weights = None
            if self.inflection_weight != 1.0:
                weights = inflection_weights(actions, t, self.chunk, self.inflection_weight)
            decisions.append(Decision(t, list(target), memory, mask, weights))
        last = decisions[-1].t + 1  # frames after the last decision reach no decision
        features = None if self.features is None else np.asarray(self.features(e)[:last])
        return EpisodeSequence(
            instruction=episode.instruction, history=tuple(int(a) for a in actions[: last - 1]), decisions=decisions,
            rgb=None if features is not None else np.array(episode.rgb[:last]), features=features,
            episode_id=episode.episode_id,
        )


class AsSequences(Dataset):
    """Single-decision ``TrainingSample``s without memory (e.g. VL QA frames) as ``EpisodeSequence``s
    of their recent frames: one decision at the last frame, the sample's history as executed actions."""

    def __init__(self, samples: Dataset) -> None:
        self.samples = samples

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> EpisodeSequence:
        s = self.samples[i]
        if len(s.memory_rgb) or (s.memory_features is not None and len(s.memory_features)):
            raise ValueError(f"AsSequences: sample {s.episode_id} t={s.t} has memory frames; only memory-free samples convert")
        frames = len(s.recent_rgb) if s.recent_features is None else len(s.recent_features)
        decision = Decision(frames - 1, list(s.target), [], None, s.target_weights, s.answer)
        return EpisodeSequence(
            instruction=s.instruction, history=tuple(s.history)[-(frames - 1):] if frames > 1 else (),
            decisions=[decision], rgb=None if s.recent_features is not None else s.recent_rgb,
            features=s.recent_features, episode_id=s.episode_id,
        )


# --------------------------------------------------------------------------- the artifact
def key(cfg: DictConfig) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "episodes": episodes.key(cfg),
        "encoder": encoder.key(cfg),
        "expert": resolved_dict(cfg.expert),
        "collect": {k: v for k, v in resolved_dict(cfg.collect).items() if k not in ("num_workers", "num_envs")},
    }


def path(cfg: DictConfig, ctx: RunContext) -> Path:
    """Where the demos of ``cfg`` live (complete or not)."""
    return artifact_path(ctx.cache_dir, "demos", key(cfg))


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    target = path(cfg, ctx)
    return build_once(target, lambda: _collect(cfg, ctx, target))


def _collect(cfg: DictConfig, ctx: RunContext, target: Path) -> None:
    split = episodes.for_split(cfg, ctx, cfg.collect.split)
    if cfg.collect.num_episodes is not None:
        split = split[: int(cfg.collect.num_episodes)]
    with building(target, key(cfg)) as tmp:
        job = RolloutJob(
            rollout_parts,
            dict(
                simulator=resolved_dict(cfg.simulator),
                memory=resolved_dict(cfg.memory),
                policy=ExpertPolicy(float(cfg.collect.noise), int(cfg.collect.noise_length), int(cfg.seed)),
                expert=resolved_dict(cfg.expert),
                num_envs=int(cfg.collect.num_envs),
                encoder_loader=encoder.loader(cfg, ctx),
                hooks=[EpisodeWriter(tmp, only_successful=bool(cfg.collect.only_successful))],
                step_noise=(float(cfg.collect.forward_noise), float(cfg.collect.turn_noise)),
            ),
        )
        results = run_rollouts(job, split, int(cfg.collect.num_workers), description="collect demos")
        kept = sum(1 for p in tmp.iterdir() if (p / "meta.json").is_file())
        sr = sum(r.metrics["sr"] for r in results) / max(1, len(results))
        ctx.logger.log_metrics({"collect/episodes": len(results), "collect/kept": kept, "collect/expert_sr": sr})
        print(f"collected {len(results)} expert episodes (noisy steps), expert SR {sr:.1%}, kept {kept}")
