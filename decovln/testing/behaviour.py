"""Behaviour contracts per plugin family, on plugins built from their composed (``scale=smoke``) config.

* memory: every ``select`` returns sorted, unique frames among the eligible ones (observed, outside
  the recent window), at most ``k``, a token mask row per frame, within ``live_frames()`` for a
  bounded strategy; ``reset`` clears the episode; ``nbytes`` is a non-negative int.
* policy: one valid chunk (1..``CHUNK_SIZE`` actions) per context and call; ``end_episode`` leaves no
  state keyed by the ended episode's id.
* simulator: gymnasium's ``check_env``; ``reset`` under a seed, and with an episode, is
  deterministic; ``forward_step`` / ``turn_angle`` positive; ``set_step_noise(0, 0)`` accepted.
* correction: a collection with a budget keeps exactly that many pairs.
"""

from __future__ import annotations

import dataclasses
import inspect
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium.utils.env_checker import check_env
from omegaconf import DictConfig

from decovln.core.actions import CHUNK_SIZE, Action, ActionChunk
from decovln.core.interfaces import (
    CORRECTIONS,
    DATASETS,
    ENCODERS,
    MEMORY,
    POLICIES,
    SIMULATORS,
    CorrectionStrategy,
    MemoryStrategy,
    Policy,
    PolicyContext,
    Simulator,
)
from decovln.core.types import FrameRecord, MemorySelection
from decovln.pipeline.builders import rollout_parts
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph.correction import CorrectionHook, collect_corrections, count_pairs
from decovln.pipeline.graph.episodes import dataset_options
from decovln.pipeline.parallel import RolloutJob
from decovln.testing.configs import NO_PLUGIN, ContractError

CORRECTION_POLICY = {"name": "forward", "stop_after": 48}
"""Drives the agent off the reference path deterministically, so every strategy has states to label."""


def synthetic_frames(n: int, dim: int = 16, side: int = 32, seed: int = 0) -> list[FrameRecord]:
    """``n`` frames along a straight walk: random RGB, depth 0.5..5 m, unit embeddings of ``dim``."""
    rng = np.random.default_rng(seed)
    frames = []
    for t in range(n):
        emb = rng.normal(size=dim).astype(np.float32)
        frames.append(FrameRecord(t, rng.integers(0, 256, (side, side, 3), dtype=np.uint8),
                                  rng.uniform(0.5, 5.0, (side, side, 1)).astype(np.float32),
                                  (0.25 * t, 0.0, 0.0), emb / np.linalg.norm(emb)))
    return frames


def check_memory(make: Callable[[], MemoryStrategy], lengths: tuple[int, ...] = (30, 7), dim: int = 16) -> None:
    """The memory contract over episodes of ``lengths`` frames, one strategy reset between them."""
    memory = make()
    name = type(memory).__name__
    instruction = torch.nn.functional.normalize(torch.randn(dim), dim=0)
    for episode, n in enumerate(lengths):
        memory.reset(instruction)
        if memory.select().indices:
            raise ContractError(f"memory {name}: select() right after reset returned {memory.select().indices}; "
                                "reset must clear the episode")
        frames, selections = synthetic_frames(n, dim, seed=episode), {}
        for record in frames:
            memory.observe(record)
            selection = selections[record.t] = memory.select()
            indices, eligible = list(selection.indices), max(0, record.t + 1 - memory.recent_window)
            where = f"memory {name}, episode {episode}, after frame t={record.t}: select() = {indices}"
            if any(not isinstance(i, int | np.integer) for i in indices):
                raise ContractError(f"{where}: indices must be ints")
            if indices != sorted(set(indices)):
                raise ContractError(f"{where}: indices must be sorted and unique")
            if indices and not 0 <= indices[0] <= indices[-1] < eligible:
                raise ContractError(f"{where}: indices must be eligible frames 0..{eligible - 1} "
                                    f"(observed, outside the recent window of {memory.recent_window})")
            if len(indices) > memory.k:
                raise ContractError(f"{where}: more than k={memory.k} frames")
            if selection.token_mask is not None and len(selection.token_mask) != len(indices):
                raise ContractError(f"{where}: token_mask needs one row per frame")
            if not memory.needs_all_frames and not set(indices) <= set(memory.live_frames()):
                raise ContractError(f"{where}: outside live_frames() {sorted(memory.live_frames())}")
            if not isinstance(memory.nbytes, int | np.integer) or memory.nbytes < 0:
                raise ContractError(f"memory {name}: nbytes = {memory.nbytes!r} must be a non-negative int")
        check_replay(make, instruction, frames, selections, f"memory {name}, episode {episode}")


def check_replay(make: Callable[[], MemoryStrategy], instruction: torch.Tensor, frames: list[FrameRecord],
                 selections: dict[int, MemorySelection], where: str) -> None:
    """``replay`` of every step, and of every third, gives what observe-and-select gave step by step."""
    for steps in (sorted(selections), sorted(selections)[::3]):
        memory = make()
        memory.reset(instruction)
        replayed = memory.replay(frames, steps)
        if sorted(replayed) != steps:
            raise ContractError(f"{where}: replay(frames, steps) answered steps {sorted(replayed)}, asked {steps}")
        for t in steps:
            got, want = replayed[t], selections[t]
            same_mask = (got.token_mask is None) == (want.token_mask is None) and (
                got.token_mask is None or np.array_equal(got.token_mask, want.token_mask))
            if list(got.indices) != list(want.indices) or not same_mask:
                raise ContractError(f"{where}: replay gave {list(got.indices)} at t={t}, observe-and-select gave "
                                    f"{list(want.indices)} (and token masks must match); replay must return what "
                                    "the step-by-step loop returns")


def contexts_for(simulator: Simulator, dim: int, episodes: int = 2) -> list[PolicyContext]:
    """One first-step context per episode the simulator starts (``reset(seed=i)``)."""
    contexts = []
    for i in range(episodes):
        obs, _ = simulator.reset(seed=i)
        emb = np.random.default_rng(i).normal(size=dim).astype(np.float32)
        record = FrameRecord(0, obs["rgb"], obs.get("depth"), tuple(float(v) for v in obs["pose"]),
                             emb / np.linalg.norm(emb))
        contexts.append(PolicyContext(simulator.episode, 0, simulator.agent_state, [], [record],
                                      expert_action=Action.MOVE_FORWARD))
    return contexts


def check_policy(policy: Policy, contexts: list[PolicyContext]) -> None:
    """One valid chunk per context; no state keyed by an episode id survives its ``end_episode``."""
    name = type(policy).__name__
    policy.reset(len(contexts))
    chunks = policy.act(contexts)
    if not isinstance(chunks, list) or len(chunks) != len(contexts):
        raise ContractError(f"policy {name}: act() of {len(contexts)} contexts returned {chunks!r}; "
                            "needs a list of one ActionChunk per context")
    for chunk in chunks:
        if not isinstance(chunk, ActionChunk) or not 1 <= len(chunk) <= CHUNK_SIZE:
            raise ContractError(f"policy {name}: {chunk!r} is not an ActionChunk of 1..{CHUNK_SIZE} actions")
    if type(policy).prepare is not Policy.prepare:  # what prepare computes early must not change act
        policy.reset(len(contexts))
        policy.prepare([dataclasses.replace(c, memory=[], memory_token_mask=None) for c in contexts])
        prepared = policy.act(contexts)
        if [c.actions for c in prepared] != [c.actions for c in chunks]:
            raise ContractError(f"policy {name}: act() after prepare() gave {[c.actions for c in prepared]}, "
                                f"without it {[c.actions for c in chunks]}; prepare may only compute early what act "
                                "would compute")
    if policy.blind:  # the loop gives a blind policy black frames and no memory: it must act the same
        policy.reset(len(contexts))
        dark = policy.act([dataclasses.replace(c, memory=[], memory_token_mask=None, recent=[_black(r) for r in c.recent])
                           for c in contexts])
        if [c.actions for c in dark] != [c.actions for c in chunks]:
            raise ContractError(f"policy {name}: blind, yet act() with black frames and no memory gave "
                                f"{[c.actions for c in dark]}, with its frames {[c.actions for c in chunks]}; "
                                "set blind = False if it reads its observations")
    for ctx in contexts:
        policy.end_episode(ctx.episode.episode_id)
        kept = [attr for attr, value in vars(policy).items()
                if isinstance(value, dict | set) and ctx.episode.episode_id in value]
        if kept:
            raise ContractError(f"policy {name}: after end_episode({ctx.episode.episode_id!r}) the episode is "
                                f"still in self.{', self.'.join(kept)}")


def check_simulator(make: Callable[[], Simulator]) -> None:
    """gymnasium's env checker, deterministic resets, the step sizes core plans with."""
    sim = make()
    name = type(sim).__name__
    for attr in ("forward_step", "turn_angle"):
        value = getattr(sim, attr, None)
        if not isinstance(value, float) or value <= 0:
            raise ContractError(f"simulator {name}: Simulator.{attr} = {value!r} must be a positive float")
    sim.set_step_noise(0.0, 0.0)
    check_env(sim, skip_render_check=True)
    first, _ = sim.reset(seed=3)
    episode = sim.episode
    again, _ = sim.reset(seed=3)
    if sim.episode.episode_id != episode.episode_id or not _same_obs(first, again):
        raise ContractError(f"simulator {name}: reset(seed=3) twice gave different episodes or observations")
    replay, _ = sim.reset(options={"episode": episode})
    if not _same_obs(first, replay):
        raise ContractError(f"simulator {name}: reset(options={{'episode': ...}}) of the seed-3 episode "
                            "observes differently from reset(seed=3)")
    sim.set_observations(False)  # a blind policy's episode: same observation layout and geometry
    blind, _ = sim.reset(options={"episode": episode})
    sim.set_observations(True)
    if blind.keys() != first.keys() or any(np.asarray(blind[k]).shape != np.asarray(first[k]).shape
                                           or np.asarray(blind[k]).dtype != np.asarray(first[k]).dtype for k in first):
        raise ContractError(f"simulator {name}: after set_observations(False) reset observes "
                            f"{_layout(blind)}, not {_layout(first)}")
    if not np.array_equal(blind["pose"], first["pose"]) or not _same_obs(first, sim.reset(options={"episode": episode})[0]):
        raise ContractError(f"simulator {name}: set_observations changed the pose, or set_observations(True) "
                            "did not bring the rendered frames back")
    sim.close()


def _layout(obs: dict[str, Any]) -> dict[str, tuple]:
    return {k: (np.asarray(v).shape, str(np.asarray(v).dtype)) for k, v in obs.items()}


def _black(record: FrameRecord) -> FrameRecord:
    return dataclasses.replace(record, rgb=np.zeros_like(record.rgb), embedding=None, depth_estimate=None,
                               depth=None if record.depth is None else np.zeros_like(record.depth))


def _same_obs(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)


def check_correction(strategy: CorrectionStrategy, cfg: DictConfig, budget: int = 4) -> None:
    """A round collected with ``budget`` keeps exactly ``budget`` pairs (``cfg``: a smoke config;
    its memory must need no encoder, e.g. ``memory=uniform``)."""
    sim = SIMULATORS.build(resolved_dict(cfg.simulator))
    episodes = DATASETS.build(dataset_options(cfg)).episodes("train", sim)
    sim.close()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        hook = CorrectionHook(strategy, 1, root, resolved_dict(cfg.expert))
        job = RolloutJob(rollout_parts, dict(simulator=resolved_dict(cfg.simulator), memory=resolved_dict(cfg.memory),
                                             policy=CORRECTION_POLICY, num_envs=1, expert=resolved_dict(cfg.expert),
                                             hooks=[hook], per_step=True))
        kept = collect_corrections(job, root, episodes, budget, num_workers=1, round_episodes=2)
        if kept != budget or count_pairs(root) != budget:
            raise ContractError(f"correction {type(strategy).__name__}: budget {budget}, kept {kept}, "
                                f"stored {count_pairs(root)} pairs; a round keeps exactly its budget")


def build_policy_alone(node: dict[str, Any]) -> Policy:
    """A policy from its node as a test builds it without the pipeline: a one-line ``corpus`` where it
    trains a tokenizer, and a fresh vision tower for ``vision_init: encoder`` (the pipeline's encoder)."""
    node = dict(node)
    if node.get("vision_init") == "encoder":
        node["vision_init"] = None
    extra = {"corpus": ["go to the kitchen"]} if "corpus" in inspect.signature(POLICIES.get(node["name"])).parameters else {}
    return POLICIES.build(node, **extra)


def check_behaviour(group: str, cfg: DictConfig) -> None:
    """The behaviour contract of ``cfg[group]`` (``cfg``: composed at ``scale=smoke``)."""
    node = resolved_dict(cfg[group])
    if NO_PLUGIN.get(group) == node.get("name"):
        return
    if group == "memory":
        check_memory(lambda: MEMORY.build(node))
    elif group == "policy":
        sim = SIMULATORS.build(resolved_dict(cfg.simulator))
        check_policy(build_policy_alone(node), contexts_for(sim, ENCODERS.build(resolved_dict(cfg.encoder)).dim))
        sim.close()
    elif group == "simulator":
        check_simulator(lambda: SIMULATORS.build(node))
    elif group == "correction":
        check_correction(CORRECTIONS.build(node), cfg)
