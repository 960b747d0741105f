"""Artifacts of corrective fine-tuning: correction data, the VL QA set, ECF checkpoints.

Round ``i`` (1-based; ``correction.iterations`` of them, one for ``trust_region``) collects with
the policy of round ``i - 1`` (round 0 = the SFT artifact) into
``<cache>/correction/<hash(policy key, correction cfg, ecf collection cfg, round)>``, then fine-tunes
**the SFT checkpoint** on the correction data of rounds ``1..i`` mixed with replayed SFT demo
samples and the VL QA set into ``<cache>/ecf/<hash>``. Every method's final checkpoint is thus SFT
plus one fine-tuning on exactly ``ecf.budget`` pairs (split evenly over the rounds), so methods
compare at equal data and equal training. A τ sweep reuses the SFT checkpoint and the demos.
A policy that ``trains_on`` episodes gets each correction episode whole, its pairs' steps labelled
(``CorrectionEpisodes``), and replayed demo episodes; ``ecf.mix`` ratios then count episodes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig
from torch.utils.data import ConcatDataset, Dataset, Subset

from decovln.core.artifacts import artifact_path, atomic_write_json, build_once, building, config_hash
from decovln.core.components import build_policy, rollout_parts
from decovln.core.config import plain
from decovln.core.demos import cached_frame_features
from decovln.core.correction import (
    CorrectionEpisodes,
    CorrectionHook,
    CorrectionSamples,
    collect_corrections,
    collection_stats,
)
from decovln.core.interfaces import CORRECTIONS, CorrectionStrategy, SIMULATORS, TrainablePolicy
from decovln.core.parallel import RolloutJob
from decovln.core.pipeline import (
    TRAINING_OPTIONS,
    demos_artifact,
    demos_key,
    encoder_loader,
    episodes_for,
    sft_artifact,
    sft_key,
)
from decovln.core.progress import print_table
from decovln.core.tasks import RunContext
from decovln.core.training import fit, score_samples
from decovln.core.vlqa import QASamples, write_qa_set

COLLECT_OPTIONS = ("split", "budget", "round_episodes", "forward_noise", "turn_noise", "max_pairs_per_episode")
TRAIN_OPTIONS = ("mix", "optim", "data", "vlqa_frames_per_scene")


def strategy(cfg: DictConfig) -> CorrectionStrategy:
    if cfg.correction.name == "none":
        raise ValueError("correction=none has no correction stage; choose correction=trust_region or correction=dagger")
    return CORRECTIONS.build(cfg.correction)


def round_budget(cfg: DictConfig, iteration: int) -> int:
    """``ecf.budget`` split over the rounds (the first rounds take the remainder)."""
    n, budget = strategy(cfg).iterations, int(cfg.ecf.budget)
    return budget // n + (1 if iteration <= budget % n else 0)


def correction_key(cfg: DictConfig, iteration: int) -> dict[str, Any]:
    policy = sft_key(cfg) if iteration == 1 else ecf_key(cfg, iteration - 1)
    collect = {k: plain(cfg.ecf)[k] for k in COLLECT_OPTIONS}
    return {"policy": policy, "correction": plain(cfg.correction), "collect": collect, "round": iteration}


def ecf_trainer(cfg: DictConfig) -> dict[str, Any]:
    """The ``trainer`` group with ``ecf.trainer``'s overrides (e.g. fewer epochs for fine-tuning)."""
    return {**plain(cfg.trainer), **plain(cfg.ecf.trainer)}


ECF_FORMAT = 2  # 2: with a frozen vision tower, correction and replay samples read cached features (as SFT)


def ecf_key(cfg: DictConfig, iteration: int | None = None) -> dict[str, Any]:
    iteration = strategy(cfg).iterations if iteration is None else iteration
    trainer = {k: v for k, v in ecf_trainer(cfg).items() if k in TRAINING_OPTIONS}
    return {"format": ECF_FORMAT, "sft": sft_key(cfg), "data": [correction_key(cfg, j) for j in range(1, iteration + 1)],
            "replay": demos_key(cfg), "train": {k: plain(cfg.ecf)[k] for k in TRAIN_OPTIONS},
            "trainer": trainer, "seed": int(cfg.seed)}


def policy_for_round(cfg: DictConfig, ctx: RunContext, iteration: int) -> Path:
    return sft_artifact(cfg, ctx) if iteration == 1 else ecf_artifact(cfg, ctx, iteration - 1)


def correction_artifact(cfg: DictConfig, ctx: RunContext, iteration: int) -> Path:
    """The correction data of round ``iteration`` (collected now when missing), with ``stats.json``."""
    key = correction_key(cfg, iteration)
    path = artifact_path(ctx.cache_dir, "correction", key)
    return build_once(path, lambda: _collect_corrections(cfg, ctx, iteration, path, key))


def _collect_corrections(cfg: DictConfig, ctx: RunContext, iteration: int, path: Path,
                         key: dict[str, Any]) -> None:
    checkpoint = policy_for_round(cfg, ctx, iteration)
    episodes = episodes_for(cfg, ctx, cfg.ecf.split)
    order = np.random.default_rng([int(cfg.seed), iteration]).permutation(len(episodes))
    sim = plain(cfg.simulator)
    with building(path, key) as tmp:
        hook = CorrectionHook(strategy(cfg), iteration, tmp, plain(cfg.expert),
                              max_pairs_per_episode=cfg.ecf.get("max_pairs_per_episode"))
        job = RolloutJob(rollout_parts, dict(
            simulator=sim, memory=plain(cfg.memory), policy=plain(cfg.policy), expert=plain(cfg.expert),
            num_envs=int(cfg.ecf.num_envs), checkpoint=str(checkpoint), encoder_loader=encoder_loader(cfg, ctx),
            hooks=[hook], per_step=True,
            step_noise=(float(cfg.ecf.forward_noise), float(cfg.ecf.turn_noise)),
        ))
        budget = round_budget(cfg, iteration)
        kept = collect_corrections(job, tmp, [episodes[i] for i in order], budget, int(cfg.ecf.num_workers),
                                   int(cfg.ecf.round_episodes), label=f"{cfg.correction.name} round {iteration}")
        if kept < budget:
            print(f"warning: {cfg.correction.name} round {iteration}: the {len(episodes)} {cfg.ecf.split} episodes "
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


def vlqa_key(cfg: DictConfig) -> dict[str, Any]:
    """The visual-language QA set: frames rendered from the simulator's scenes."""
    return {"simulator": plain(cfg.simulator), "frames_per_scene": int(cfg.ecf.vlqa_frames_per_scene), "seed": int(cfg.seed)}


def vlqa_artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    key = vlqa_key(cfg)
    path = artifact_path(ctx.cache_dir, "vlqa", key)

    def build() -> None:
        with building(path, key) as tmp:
            count = write_qa_set(SIMULATORS.build(plain(cfg.simulator)), tmp, int(cfg.ecf.vlqa_frames_per_scene), int(cfg.seed))
            print(f"VL QA set: {count} questions")

    return build_once(path, build)


def mixture(correction: Dataset, extras: dict[str, tuple[Dataset, float]], seed: int) -> tuple[Dataset, dict[str, int]]:
    """The correction samples plus ``ratio * len(correction)`` samples drawn from each extra set
    (without replacement while it has enough)."""
    rng = np.random.default_rng([seed, 6])
    parts, counts = [correction], {"correction": len(correction)}
    for name, (dataset, ratio) in extras.items():
        n = int(round(float(ratio) * len(correction)))
        if n and not len(dataset):
            raise ValueError(f"ecf.mix.{name}={ratio}: the {name} set is empty")
        if n:
            parts.append(Subset(dataset, rng.choice(len(dataset), n, replace=n > len(dataset)).tolist()))
        counts[name] = n
    return ConcatDataset(parts), counts


def probe_loss(policy: TrainablePolicy, samples: Dataset, batch_size: int = 8) -> float:
    """Mean loss of ``policy`` on ``samples`` (no augmentation), in eval mode."""
    return score_samples(policy, samples, batch_size)["loss"]


def correction_samples(cfg: DictConfig, ctx: RunContext, iteration: int, policy: TrainablePolicy) -> tuple[Dataset, dict[str, tuple[Dataset, float]]]:
    """The correction data of rounds ``1..iteration`` in the form the policy trains on (pairs, or
    whole episodes with the pairs' steps labelled) and the extra sets mixed in beside it."""
    from decovln.core.stages.sft import chunk_samples

    roots = [correction_artifact(cfg, ctx, j) for j in range(1, iteration + 1)]
    if policy.trains_on == "episodes":
        if float(cfg.ecf.mix.vlqa):
            raise ValueError(f"ecf.mix.vlqa={cfg.ecf.mix.vlqa}: policy {cfg.policy.name!r} trains on episodes and "
                             "cannot answer VL questions; set ecf.mix.vlqa=0")
        correction = CorrectionEpisodes(roots, lambda store: cached_frame_features(policy, store))
        return correction, {"replay": (chunk_samples(cfg, ctx, demos_artifact(cfg, ctx), policy), cfg.ecf.mix.replay)}
    frozen = bool(cfg.sft.optim.freeze_vision)  # as in SFT: the frozen tower's cached features, not pixels
    correction = CorrectionSamples(roots, (lambda store: cached_frame_features(policy, store)) if frozen else None)
    return correction, {"replay": (chunk_samples(cfg, ctx, demos_artifact(cfg, ctx), policy), cfg.ecf.mix.replay),
                        "vlqa": (QASamples(vlqa_artifact(cfg, ctx), policy.frame_features if frozen else None), cfg.ecf.mix.vlqa)}


def train_ecf(cfg: DictConfig, ctx: RunContext, iteration: int, path: Path) -> None:
    policy = build_policy(plain(cfg.policy), str(sft_artifact(cfg, ctx)))
    correction, extras = correction_samples(cfg, ctx, iteration, policy)
    if not len(correction):
        raise ValueError(f"{cfg.correction.name}: no correction pairs were collected; nothing to fine-tune on")
    train, counts = mixture(correction, extras, int(cfg.seed))
    probe = Subset(train, np.random.default_rng([int(cfg.seed), 7]).permutation(len(train))[: int(cfg.ecf.probe_samples)].tolist())
    before = probe_loss(policy, probe)
    key = ecf_key(cfg, iteration)
    with building(path, key) as tmp:
        fit(policy, train, None, ecf_trainer(cfg), cfg.ecf.optim, {**plain(cfg.ecf.data), "seed": int(cfg.seed)},
            logger=ctx.logger, ckpt_dir=ctx.cache_dir / "ecf-checkpoints" / config_hash(key),
            resume=bool(cfg.ecf.resume), resume_option="ecf.resume", save_dir=tmp)
        after = probe_loss(policy, probe)
        report = {"round": iteration, "samples": counts, "probe_loss_before": before, "probe_loss_after": after}
        atomic_write_json(tmp / "ecf.json", report)
    ctx.logger.log_metrics({f"ecf/round{iteration}/probe_loss_before": before, f"ecf/round{iteration}/probe_loss_after": after})
    print_table(f"ECF round {iteration} ({cfg.correction.name})", ["samples / loss", "value"],
                [*counts.items(), ("probe loss before", before), ("probe loss after", after)])


def ecf_artifact(cfg: DictConfig, ctx: RunContext, iteration: int | None = None) -> Path:
    """The ECF checkpoint after round ``iteration`` (default: the last), built when missing."""
    iteration = strategy(cfg).iterations if iteration is None else iteration
    path = artifact_path(ctx.cache_dir, "ecf", ecf_key(cfg, iteration))
    return build_once(path, lambda: train_ecf(cfg, ctx, iteration, path))


def round_reports(cfg: DictConfig, ctx: RunContext) -> list[dict[str, Any]]:
    """Collection statistics and training report of every round (built when missing)."""
    reports = []
    for i in range(1, strategy(cfg).iterations + 1):
        stats = json.loads((correction_artifact(cfg, ctx, i) / "stats.json").read_text())
        train = json.loads((ecf_artifact(cfg, ctx, i) / "ecf.json").read_text())
        reports.append({"stats": stats, "train": train})
    return reports

