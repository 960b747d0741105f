"""Correction data of one round: a policy's rollouts labelled by the configured correction strategy.

Round ``i`` is collected by a given policy (``ecf`` passes the SFT artifact for round 1 and its own
round ``i - 1`` after that, with that policy's key) into
``<cache>/correction/<hash(policy key, correction cfg, ecf collection cfg, round)>``, with
``stats.json``. The episodes are visited in a seeded order until ``round_budget`` pairs exist.
Below: the per-step labelling hook, the budgeted collection, storage and statistics.


A collection runs the SFT (or current) policy through the one loop with ``per_step=True`` and one
``CorrectionHook``. Before every action the hook measures ``DM(s_t)`` with
``Simulator.distance_to_path`` on the episode's reference path (one field, then a lookup) and asks
the ``CorrectionStrategy`` for a ``StepLabel``:

* ``STORE``: the pair (state, the expert's action at ``s_t``, the frame, ``memory.select()`` at
  ``t`` and its token mask, the recent frames) is recorded. Its training **target chunk** is the
  expert's next ``CHUNK_SIZE`` actions from ``s_t``: the first is ``expert.next_action(s_t)``
  exactly; the rest follow the expert along a kinematic look-ahead (turns change the heading by
  ``turn_angle``; a forward step moves ``forward_step`` when the target point and the half-way point
  are navigable, else the agent stays as after a blocked move). The look-ahead only queries the
  simulator, so the running episode's metrics and step counter are untouched. (Sliding along
  walls is not modelled; the expert keeps clear of walls, so it rarely matters.)
* ``ABORT``: the episode ends here (trust region left).

``max_pairs_per_episode`` caps what one episode gives: when it has stored that many pairs it ends
(counted as ``capped``, not as an abort). Without a cap a policy stalled inside the region (say
against a wall) stores the same state and label at every step until the budget is full.

``expert_acts`` (DAgger's β) makes the expert's action the one executed (``SlotState.override``):
the rest of the policy's chunk is dropped, so the policy decides again from the state actually
reached (a policy that ``sees_every_frame`` is asked at the expert's step too, and its action
discarded).

Storage of one collection (``CorrectionStore``)::

    <root>/records/<episode>.json    per-step DM and labels, pairs, aborted (every episode)
    <root>/episodes/<episode>/       frames etc. (``demos.write_episode``) + pairs.json + masks.npy
    <root>/stats.json

``collect_corrections`` runs episodes in rounds until ``budget`` pairs exist, then keeps exactly
``budget`` (in episode order, so the result does not depend on the number of workers).
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig
from torch.utils.data import Dataset

from decovln.core import geometry
from decovln.core.actions import CHUNK_SIZE, Action
from decovln.core.atomic import atomic_write_json
from decovln.core.interfaces import (
    CORRECTIONS,
    EXPERTS,
    RECENT_FRAMES,
    CorrectionStrategy,
    Expert,
    Simulator,
    StepLabel,
)
from decovln.core.progress import print_table
from decovln.core.rollout import EpisodeResult, RolloutHook, SlotState
from decovln.core.types import AgentState, Decision, Episode, EpisodeSequence, StateActionPair, TrainingSample
from decovln.pipeline.builders import rollout_parts
from decovln.pipeline.cache import artifact_path, build_once, building
from decovln.pipeline.config import resolved_dict, train_seed
from decovln.pipeline.graph import encoder, episodes
from decovln.pipeline.graph.demos import (
    EpisodeStore,
    FrameFeatures,
    episode_folder_name,
    episode_sample,
    write_episode,
)
from decovln.pipeline.parallel import RolloutJob, run_rollouts
from decovln.pipeline.tasks import RunContext

COLLECT_OPTIONS = ("split", "budget", "round_episodes", "forward_noise", "turn_noise", "max_pairs_per_episode")

DEFAULT_DM_BINS = (0.0, 0.1, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0)


def reference_xy(episode: Episode) -> np.ndarray:
    """The episode's reference path ``[N, 2]`` (ground plane): the ``P_exp`` of Algorithm 1."""
    return np.array([geometry.position_to_xy(p) for p in episode.reference_path], dtype=np.float64).reshape(-1, 2)


def expert_chunk(sim: Simulator, expert: Expert, state: AgentState, episode: Episode, forward_step: float,
                 turn_angle: float, size: int = CHUNK_SIZE) -> list[Action]:
    """The expert's next ``size`` actions from ``state`` (kinematic look-ahead; ends at a STOP)."""
    s, chunk = state.copy(), []
    turn = math.radians(turn_angle)
    while len(chunk) < size:
        action = expert.next_action(sim, s, episode)
        chunk.append(action)
        if action == Action.STOP:
            break
        if action == Action.MOVE_FORWARD:
            delta = forward_step * np.array([math.cos(s.heading), math.sin(s.heading)])
            if sim.is_navigable(s.position + delta) and sim.is_navigable(s.position + 0.5 * delta):
                s.position = s.position + delta
        else:
            s.heading = geometry.wrap_angle(s.heading + (turn if action == Action.TURN_LEFT else -turn))
    return chunk


class CorrectionHook(RolloutHook):
    """Per-step labelling of one collection round; writes each finished episode under ``root``.

    Picklable into rollout workers: the expert is built there from ``expert_cfg`` on first use.
    It records whole episodes (pairs index any of their frames), so the loop holds every frame.
    """

    needs_all_frames = True
    needs_memory = True  # each stored pair keeps the memory's selection

    def __init__(self, strategy: CorrectionStrategy, iteration: int, root: str | Path,
                 expert_cfg: Mapping[str, Any], max_pairs_per_episode: int | None = None) -> None:
        if max_pairs_per_episode is not None and max_pairs_per_episode < 1:
            raise ValueError(f"ecf.max_pairs_per_episode={max_pairs_per_episode} must be >= 1 or null (no cap)")
        self.max_pairs = max_pairs_per_episode
        self.strategy, self.iteration, self.root = strategy, int(iteration), Path(root)
        self.expert_cfg = dict(expert_cfg)
        self._expert: Expert | None = None
        self._episodes: dict[int, dict[str, Any]] = {}

    @property
    def expert(self) -> Expert:
        if self._expert is None:
            self._expert = EXPERTS.build(self.expert_cfg)
        return self._expert

    def on_start(self, slot: int, state: SlotState, sim: Simulator) -> None:
        self._episodes[slot] = {"path": reference_xy(state.episode), "dm": [], "labels": [], "pairs": [], "capped": False}

    def on_decision(self, slot: int, state: SlotState, sim: Simulator) -> bool:
        record, episode, t = self._episodes[slot], state.episode, state.t
        if self.max_pairs is not None and len(record["pairs"]) >= self.max_pairs:
            record["capped"] = True
            return False
        agent = sim.agent_state
        dm = float(sim.distance_to_path(agent.position, record["path"]))
        label = self.strategy.label(dm)
        record["dm"].append(dm)
        record["labels"].append(label.value)
        if label == StepLabel.ABORT:
            return False
        expert_acts = self.strategy.expert_acts(self.iteration, episode.episode_id, t)
        if label == StepLabel.STORE or expert_acts:
            chunk = expert_chunk(sim, self.expert, agent, episode, sim.forward_step, sim.turn_angle)
        if label == StepLabel.STORE:
            selection = state.memory.select() if state.memory is not None else None
            record["pairs"].append(StateActionPair(
                episode_id=episode.episode_id, t=t, state=agent, expert_action=chunk[0], frame_index=t,
                memory=list(selection.indices) if selection is not None else [],
                recent=list(range(max(0, t - RECENT_FRAMES + 1), t + 1)), distance_to_path=dm,
                target=chunk, token_mask=None if selection is None else selection.token_mask,
            ))
        if expert_acts:
            state.override = chunk[0]
        return True

    def on_end(self, slot: int, state: SlotState, result: EpisodeResult, sim: Simulator) -> None:
        record = self._episodes.pop(slot)
        pairs: list[StateActionPair] = record["pairs"]
        name = episode_folder_name(state.episode.episode_id)
        if pairs:
            folder = write_episode(self.root / "episodes", state, result)
            write_pairs(folder, pairs)
        atomic_write_json(self.root / "records" / f"{name}.json", {
            "episode_id": state.episode.episode_id, "dm": record["dm"], "labels": record["labels"],
            "pairs": len(pairs), "aborted": result.aborted and not record["capped"], "capped": record["capped"],
            "steps": len(result.actions), "sr": result.metrics["sr"],
        })


# --------------------------------------------------------------------------- storage
def _pair_json(p: StateActionPair) -> dict[str, Any]:
    d = asdict(p)
    d.pop("token_mask")
    d["state"] = [float(p.state.position[0]), float(p.state.position[1]), float(p.state.heading)]
    d["expert_action"] = int(p.expert_action)
    d["target"] = [int(a) for a in p.target]
    return d


def write_pairs(folder: Path, pairs: Sequence[StateActionPair]) -> None:
    """``pairs.json`` (and ``masks.npy``, the stacked token masks, when the memory has them)."""
    masks = [p.token_mask for p in pairs]
    if any(m is not None for m in masks):
        rows = max(len(m) for m in masks if m is not None)
        width = next(m.shape[1] for m in masks if m is not None)
        stacked = np.zeros((len(pairs), rows, width), dtype=bool)
        for i, m in enumerate(masks):
            if m is not None:
                stacked[i, : len(m)] = m
        np.save(folder / "masks.npy", stacked)
    atomic_write_json(folder / "pairs.json", [_pair_json(p) for p in pairs])


def read_pairs(folder: Path) -> list[StateActionPair]:
    masks = np.load(folder / "masks.npy") if (folder / "masks.npy").exists() else None
    out = []
    for i, d in enumerate(json.loads((folder / "pairs.json").read_text())):
        x, y, h = d.pop("state")
        memory = d.pop("memory")
        out.append(StateActionPair(
            **{k: v for k, v in d.items() if k not in ("expert_action", "target")},
            state=AgentState(np.array([x, y]), h), memory=memory, expert_action=Action(d["expert_action"]),
            target=[Action(a) for a in d["target"]],
            token_mask=None if masks is None else masks[i, : len(memory)],
        ))
    return out


class CorrectionSamples(Dataset):
    """``TrainingSample``s of the stored pairs of one or more collections (frames memory-mapped).

    ``features_of(store)`` (e.g. ``demos.cached_frame_features``) gives the frames' cached features,
    which then replace the RGB frames, as the SFT samples of a frozen vision tower do."""

    def __init__(self, roots: Sequence[str | Path],
                 features_of: Callable[[EpisodeStore], FrameFeatures | None] | None = None) -> None:
        self.stores = [EpisodeStore(Path(r) / "episodes") for r in roots if (Path(r) / "episodes").is_dir()]
        self.features = [features_of(store) if features_of is not None else None for store in self.stores]
        self.index: list[tuple[int, int, StateActionPair]] = []
        for s, store in enumerate(self.stores):
            for e, folder in enumerate(store.folders):
                self.index.extend((s, e, p) for p in read_pairs(folder))

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> TrainingSample:
        s, e, pair = self.index[i]
        episode = self.stores[s].load(e)
        memory_features = recent_features = None
        if self.features[s] is not None:
            cached = self.features[s](e)
            memory_features, recent_features = cached[pair.memory], cached[pair.recent]
            memory = recent = np.zeros((0, *episode.rgb.shape[1:]), np.uint8)
        else:
            recent = np.asarray(episode.rgb[pair.recent])
            memory = np.asarray(episode.rgb[pair.memory]) if pair.memory else np.zeros((0, *recent.shape[1:]), np.uint8)
        return TrainingSample(
            instruction=episode.instruction, memory_rgb=memory, recent_rgb=recent, target=list(pair.target),
            memory_token_mask=pair.token_mask, episode_id=pair.episode_id, t=pair.t,
            history=tuple(int(a) for a in episode.actions[: pair.t]),
            memory_features=memory_features, recent_features=recent_features,
        )


class CorrectionEpisodes(Dataset):
    """The stored correction episodes as whole-episode samples, for policies that ``trains_on``
    episodes (VLN-CE's DAgger): the trajectory as executed, with the frames' cached features
    (``features_of(store)``, e.g. ``demos.cached_frame_features``), cut after its last pair; each
    pair's step has the expert's action as target, weight 1, every other step weight 0."""

    def __init__(self, roots: Sequence[str | Path], features_of: Callable[[EpisodeStore], FrameFeatures | None]) -> None:
        self.stores = [EpisodeStore(Path(r) / "episodes") for r in roots if (Path(r) / "episodes").is_dir()]
        self.features = [features_of(store) for store in self.stores]
        self.index = [(s, e, read_pairs(folder)) for s, store in enumerate(self.stores)
                      for e, folder in enumerate(store.folders)]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> TrainingSample:
        s, e, pairs = self.index[i]
        episode = self.stores[s].load(e)
        steps = max(p.t for p in pairs) + 1
        target, weights = np.asarray(episode.actions[:steps], dtype=np.int64).copy(), np.zeros(steps, np.float32)
        for p in pairs:
            target[p.t], weights[p.t] = int(p.expert_action), 1.0
        return episode_sample(episode, target, weights, self.features[s](e))


class CorrectionSequences(Dataset):
    """The stored correction episodes as stream-packed ``EpisodeSequence``s, for policies that
    ``trains_on`` sequences: the trajectory as executed (cut after its last pair), each stored pair a
    decision at its step with the expert's target chunk and the memory selection the loop gave then.
    ``features_of(store)`` gives cached frame features (``None``: the RGB frames)."""

    def __init__(self, roots: Sequence[str | Path],
                 features_of: Callable[[EpisodeStore], FrameFeatures | None] | None = None) -> None:
        self.stores = [EpisodeStore(Path(r) / "episodes") for r in roots if (Path(r) / "episodes").is_dir()]
        self.features = [features_of(store) if features_of is not None else None for store in self.stores]
        self.index = [(s, e, read_pairs(folder)) for s, store in enumerate(self.stores)
                      for e, folder in enumerate(store.folders)]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> EpisodeSequence:
        s, e, pairs = self.index[i]
        episode = self.stores[s].load(e)
        last = max(p.t for p in pairs) + 1
        decisions = [Decision(p.t, list(p.target), list(p.memory), p.token_mask) for p in sorted(pairs, key=lambda p: p.t)]
        features = None if self.features[s] is None else np.asarray(self.features[s](e)[:last])
        return EpisodeSequence(
            instruction=episode.instruction, history=tuple(int(a) for a in episode.actions[: last - 1]),
            decisions=decisions, rgb=None if features is not None else np.array(episode.rgb[:last]),
            features=features, episode_id=episode.episode_id,
        )


def count_pairs(root: str | Path) -> int:
    return sum(json.loads(p.read_text())["pairs"] for p in (Path(root) / "records").glob("*.json"))


# --------------------------------------------------------------------------- collection
def _trim(root: Path, episodes: Sequence[Episode], budget: int) -> int:
    """Keep the first ``budget`` pairs in episode order; drop what came after. Returns the count."""
    have = 0
    for episode in episodes:
        name = episode_folder_name(episode.episode_id)
        rec_path = root / "records" / f"{name}.json"
        if not rec_path.exists():
            continue
        record = json.loads(rec_path.read_text())
        folder = root / "episodes" / name
        if have >= budget:
            rec_path.unlink()
            shutil.rmtree(folder, ignore_errors=True)
            continue
        if have + record["pairs"] > budget:
            pairs = read_pairs(folder)[: budget - have]
            (folder / "masks.npy").unlink(missing_ok=True)
            write_pairs(folder, pairs)
            steps = pairs[-1].t + 1
            record.update(pairs=len(pairs), dm=record["dm"][:steps], labels=record["labels"][:steps], budget_stop=True)
            atomic_write_json(rec_path, record)
        have += record["pairs"]
    return have


def collect_corrections(job: RolloutJob, root: Path, episodes: Sequence[Episode], budget: int,
                        num_workers: int, round_episodes: int, label: str = "correction") -> int:
    """Roll out ``episodes`` (``job``'s hooks write under ``root``) in rounds of ``round_episodes``
    until ``budget`` pairs are stored; keep exactly ``budget``. Returns the number kept (fewer only
    when the episodes ran out)."""
    if budget < 1 or round_episodes < 1:
        raise ValueError(f"ecf.budget={budget} and ecf.round_episodes={round_episodes} must be >= 1")
    have = done = 0
    while have < budget and done < len(episodes):
        batch = list(episodes[done: done + round_episodes])
        run_rollouts(job, batch, num_workers, description=f"{label} ({have}/{budget} pairs)")
        done += len(batch)
        have = count_pairs(root)
    return _trim(root, episodes[:done], budget)


# --------------------------------------------------------------------------- statistics
def collection_stats(root: str | Path, stats_tau: float, on_path_tolerance: float,
                     bins: Sequence[float] = DEFAULT_DM_BINS) -> dict[str, Any]:
    """Pairs per episode, abort rate, DM histogram, fraction of steps stored and in the trust region."""
    records = [json.loads(p.read_text()) for p in sorted((Path(root) / "records").glob("*.json"))]
    dm = np.array([d for r in records for d in r["dm"]], dtype=np.float64)
    labels = [lab for r in records for lab in r["labels"]]
    pairs = np.array([r["pairs"] for r in records], dtype=np.float64)
    edges = [*bins, math.inf]
    counts = np.histogram(np.minimum(dm, 1e9), bins=[*bins, 1e9 + 1])[0] if len(dm) else np.zeros(len(bins), int)
    steps = max(1, len(dm))
    return {
        "episodes": len(records),
        "pairs": int(pairs.sum()),
        "pairs_per_episode": float(pairs.mean()) if len(pairs) else 0.0,
        "abort_rate": float(np.mean([r["aborted"] and not r.get("budget_stop") for r in records])) if records else 0.0,
        "capped_rate": float(np.mean([bool(r.get("capped")) for r in records])) if records else 0.0,
        "steps": len(dm),
        "stored_fraction": labels.count(StepLabel.STORE.value) / steps,
        "in_trust_region_fraction": float(np.mean((dm > on_path_tolerance) & (dm <= stats_tau))) if len(dm) else 0.0,
        "trust_region_tau": float(stats_tau),
        "dm_mean": float(dm.mean()) if len(dm) else 0.0,
        "dm_histogram": {"edges": [e if math.isfinite(e) else "inf" for e in edges], "counts": [int(c) for c in counts]},
        "sr": float(np.mean([r["sr"] for r in records])) if records else 0.0,
    }


def print_stats(title: str, stats: Mapping[str, Any]) -> None:
    rows = [(k, v) for k, v in stats.items() if k != "dm_histogram"]
    hist = stats["dm_histogram"]
    edges = hist["edges"]
    rows += [(f"DM in [{edges[i]}, {edges[i + 1]}) m", c) for i, c in enumerate(hist["counts"])]
    print_table(title, ["statistic", "value"], rows)


# --------------------------------------------------------------------------- the artifact
def strategy(cfg: DictConfig) -> CorrectionStrategy:
    if cfg.correction.name == "none":
        raise ValueError("correction=none has no correction stage; choose correction=trust_region or correction=dagger")
    return CORRECTIONS.build(cfg.correction)


def round_budget(cfg: DictConfig, iteration: int) -> int:
    """``ecf.budget`` split over the rounds (the first rounds take the remainder)."""
    n, budget = strategy(cfg).iterations, int(cfg.ecf.budget)
    return budget // n + (1 if iteration <= budget % n else 0)


def key(cfg: DictConfig, iteration: int, policy: dict[str, Any]) -> dict[str, Any]:
    """Round ``iteration`` collected by the policy whose artifact key is ``policy``."""
    options = resolved_dict(cfg.ecf)
    collect = {k: options[k] for k in COLLECT_OPTIONS}
    return {"policy": policy, "correction": resolved_dict(cfg.correction), "collect": collect, "round": iteration}


def artifact(cfg: DictConfig, ctx: RunContext, iteration: int, policy: dict[str, Any],
             checkpoint: Callable[[], Path]) -> Path:
    """The correction data of round ``iteration`` (collected now, by the policy ``checkpoint()``
    loads from, when missing)."""
    round_key = key(cfg, iteration, policy)
    path = artifact_path(ctx.cache_dir, "correction", round_key)
    return build_once(path, lambda: _collect(cfg, ctx, iteration, checkpoint(), path, round_key))


def _collect(cfg: DictConfig, ctx: RunContext, iteration: int, checkpoint: Path, path: Path,
             round_key: dict[str, Any]) -> None:
    split = episodes.for_split(cfg, ctx, cfg.ecf.split)
    order = np.random.default_rng([train_seed(cfg), iteration]).permutation(len(split))
    with building(path, round_key) as tmp:
        hook = CorrectionHook(strategy(cfg), iteration, tmp, resolved_dict(cfg.expert),
                              max_pairs_per_episode=cfg.ecf.get("max_pairs_per_episode"))
        job = RolloutJob(rollout_parts, dict(
            simulator=resolved_dict(cfg.simulator), memory=resolved_dict(cfg.memory), policy=resolved_dict(cfg.policy), expert=resolved_dict(cfg.expert),
            num_envs=int(cfg.ecf.num_envs), checkpoint=str(checkpoint), encoder_loader=encoder.loader(cfg, ctx),
            hooks=[hook], per_step=True,
            step_noise=(float(cfg.ecf.forward_noise), float(cfg.ecf.turn_noise)),
        ))
        budget = round_budget(cfg, iteration)
        kept = collect_corrections(job, tmp, [split[i] for i in order], budget, int(cfg.ecf.num_workers),
                                   int(cfg.ecf.round_episodes), label=f"{cfg.correction.name} round {iteration}")
        if kept < budget:
            print(f"warning: {cfg.correction.name} round {iteration}: the {len(split)} {cfg.ecf.split} episodes "
                  f"gave {kept} pairs < budget {budget}")
        tolerance, tau = stats_region(cfg)
        stats = {**collection_stats(tmp, tau, tolerance), "budget": budget, "round": iteration}
        atomic_write_json(tmp / "stats.json", stats)
        ctx.logger.log_metrics({f"ecf/round{iteration}/{k}": float(v) for k, v in stats.items() if not isinstance(v, dict)})


def stats_region(cfg: DictConfig) -> tuple[float, float]:
    """``(on-path tolerance, tau)`` of the collection statistics: the strategy's ``region``, else
    ``ecf.stats_on_path_tolerance`` and ``ecf.stats_tau``."""
    region = strategy(cfg).region
    if region is None:
        return float(cfg.ecf.stats_on_path_tolerance), float(cfg.ecf.stats_tau)
    return float(region[0]), float(region[1])
