"""Correction data of one round: a policy's rollouts labelled by the configured correction strategy.

Round ``i`` is collected by a given policy (``ecf`` passes the SFT artifact for round 1 and its own
round ``i - 1`` after that, with that policy's key) into
``<cache>/correction/<hash(policy key, correction cfg, ecf collection cfg, round)>``, with
``stats.json``. The episodes are visited in a seeded order until ``round_budget`` pairs exist.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from decovln.core.artifacts import artifact_path, atomic_write_json, build_once, building
from decovln.core.builders import rollout_parts
from decovln.core.config import resolved_dict, train_seed
from decovln.core.correction import CorrectionHook, collect_corrections, collection_stats
from decovln.core.graph import encoder, episodes
from decovln.core.interfaces import CORRECTIONS, CorrectionStrategy
from decovln.core.parallel import RolloutJob
from decovln.core.tasks import RunContext

COLLECT_OPTIONS = ("split", "budget", "round_episodes", "forward_noise", "turn_noise", "max_pairs_per_episode")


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
