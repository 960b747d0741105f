"""Corrective fine-tuning checkpoints (``task=ecf``), one per round.

Round ``i`` (1-based; ``correction.iterations`` of them, one for ``trust_region``) collects with
the policy of round ``i - 1`` (round 0 = the SFT artifact; ``graph.correction``), then fine-tunes
**the SFT checkpoint** on the correction data of rounds ``1..i`` mixed with replayed SFT demo
samples and the VL QA set into ``<cache>/ecf/<hash>``. Every method's final checkpoint is thus SFT
plus one fine-tuning on exactly ``ecf.budget`` pairs (split evenly over the rounds), so methods
compare at equal data and equal training. A τ sweep reuses the SFT checkpoint and the demos.
A policy that ``trains_on`` episodes gets each correction episode whole, its pairs' steps labelled
(``CorrectionEpisodes``), and replayed demo episodes; ``ecf.mix`` ratios then count episodes. So
does one that trains on stream-packed sequences: each correction episode is a sequence whose stored
pairs are its decisions (``CorrectionSequences``), mixed with demo sequences and QA frames.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig
from torch.utils.data import ConcatDataset, Dataset, Subset

from decovln.core.atomic import atomic_write_json
from decovln.core.distributed import rank, world_size
from decovln.core.entries import config_hash
from decovln.core.interfaces import TrainablePolicy
from decovln.core.progress import print_table
from decovln.pipeline.builders import build_policy
from decovln.pipeline.cache import artifact_path, build_once, building
from decovln.pipeline.config import resolved_dict, seed_key, train_seed
from decovln.pipeline.graph import correction, demos, sft, vlqa
from decovln.pipeline.graph.correction import CorrectionEpisodes, CorrectionSamples, CorrectionSequences
from decovln.pipeline.graph.demos import AsSequences, cached_frame_features
from decovln.pipeline.graph.vlqa import QASamples
from decovln.pipeline.tasks import RunContext
from decovln.pipeline.training.fit import fit, score_samples
from decovln.pipeline.training.strategy import trainer_options

FORMAT = 2  # 2: with a frozen vision tower, correction and replay samples read cached features (as SFT)
TRAIN_OPTIONS = ("mix", "optim", "data", "vlqa_frames_per_scene")


def trainer(cfg: DictConfig) -> dict[str, Any]:
    """The ``trainer`` group with ``ecf.trainer``'s overrides (e.g. fewer epochs for fine-tuning)."""
    return trainer_options({**resolved_dict(cfg.trainer), **resolved_dict(cfg.ecf.trainer)})


def optim(cfg: DictConfig) -> dict[str, Any]:
    """``ecf.optim`` with its learning rates times ``ecf.lr_scale`` (fine-tuning a trained policy
    gently: at ``lr_scale: 1`` the SFT's own rates)."""
    scale = cfg.ecf.get("lr_scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not scale > 0:
        raise ValueError(f"ecf.lr_scale={scale!r}: must be a number > 0 (1: the SFT's learning rates)")
    out = resolved_dict(cfg.ecf.optim)
    for name in ("lr_lm", "lr_vision"):
        if out.get(name) is not None:
            out[name] = out[name] * float(scale)
    return out


def key(cfg: DictConfig, iteration: int | None = None) -> dict[str, Any]:
    iteration = correction.strategy(cfg).iterations if iteration is None else iteration
    weights = sft.trainer_key(trainer(cfg))
    options = {**resolved_dict(cfg.ecf), "optim": optim(cfg)}  # (lr_scale 1: the keys as before it existed)
    return {"format": FORMAT, "sft": sft.key(cfg), "data": [correction_key(cfg, j) for j in range(1, iteration + 1)],
            "replay": demos.key(cfg), "train": {k: options[k] for k in TRAIN_OPTIONS},
            "trainer": weights, **seed_key(cfg)}


def artifact(cfg: DictConfig, ctx: RunContext, iteration: int | None = None) -> Path:
    """The ECF checkpoint after round ``iteration`` (default: the last), built when missing."""
    iteration = correction.strategy(cfg).iterations if iteration is None else iteration
    path = artifact_path(ctx.cache_dir, "ecf", key(cfg, iteration))
    return build_once(path, lambda: train(cfg, ctx, iteration, path), collective=True)


def collector_key(cfg: DictConfig, iteration: int) -> dict[str, Any]:
    """The key of the policy that collects round ``iteration``: SFT, then round ``i - 1``."""
    return sft.key(cfg) if iteration == 1 else key(cfg, iteration - 1)


def correction_key(cfg: DictConfig, iteration: int) -> dict[str, Any]:
    return correction.key(cfg, iteration, collector_key(cfg, iteration))


def correction_artifact(cfg: DictConfig, ctx: RunContext, iteration: int) -> Path:
    """Round ``iteration``'s correction data; its collecting policy is built only when the data
    are, except in a data-parallel job: there every rank first joins that policy's training (rank 0
    alone collects, and would otherwise train it inside the collection, without the other ranks)."""
    collector = (lambda: sft.artifact(cfg, ctx)) if iteration == 1 else (lambda: artifact(cfg, ctx, iteration - 1))
    if world_size() > 1:
        collector()
    return correction.artifact(cfg, ctx, iteration, collector_key(cfg, iteration), collector)


def mixture(pairs: Dataset, extras: dict[str, tuple[Dataset, float]], seed: int) -> tuple[Dataset, dict[str, int]]:
    """The correction samples plus ``ratio * len(pairs)`` samples drawn from each extra set
    (without replacement while it has enough)."""
    rng = np.random.default_rng([seed, 6])
    parts, counts = [pairs], {"correction": len(pairs)}
    for name, (dataset, ratio) in extras.items():
        n = int(round(float(ratio) * len(pairs)))
        if n and not len(dataset):
            raise ValueError(f"ecf.mix.{name}={ratio}: the {name} set is empty")
        if n:
            parts.append(Subset(dataset, rng.choice(len(dataset), n, replace=n > len(dataset)).tolist()))
        counts[name] = n
    return ConcatDataset(parts), counts


def probe_loss(policy: TrainablePolicy, samples: Dataset, batch_size: int = 8) -> float:
    """Mean loss of ``policy`` on ``samples`` (no augmentation), in eval mode."""
    return score_samples(policy, samples, batch_size)["loss"]


def samples(cfg: DictConfig, ctx: RunContext, iteration: int, policy: TrainablePolicy) -> tuple[Dataset, dict[str, tuple[Dataset, float]]]:
    """The correction data of rounds ``1..iteration`` in the form the policy trains on (pairs, or
    whole episodes with the pairs' steps labelled) and the extra sets mixed in beside it."""
    roots = [correction_artifact(cfg, ctx, j) for j in range(1, iteration + 1)]
    replay = sft.chunk_samples(cfg, ctx, demos.artifact(cfg, ctx), policy)
    if policy.trains_on == "episodes":
        if float(cfg.ecf.mix.vlqa):
            raise ValueError(f"ecf.mix.vlqa={cfg.ecf.mix.vlqa}: policy {cfg.policy.name!r} trains on episodes and "
                             "cannot answer VL questions; set ecf.mix.vlqa=0")
        pairs = CorrectionEpisodes(roots, lambda store: cached_frame_features(policy, store))
        return pairs, {"replay": (replay, cfg.ecf.mix.replay)}
    frozen = bool(cfg.sft.optim.freeze_vision)  # as in SFT: the frozen tower's cached features, not pixels
    features_of = (lambda store: cached_frame_features(policy, store)) if frozen else None
    qa = QASamples(vlqa.artifact(cfg, ctx), policy.frame_features if frozen else None)
    if policy.trains_on == "sequences":
        return CorrectionSequences(roots, features_of), {"replay": (replay, cfg.ecf.mix.replay), "vlqa": (AsSequences(qa), cfg.ecf.mix.vlqa)}
    pairs = CorrectionSamples(roots, features_of)
    return pairs, {"replay": (replay, cfg.ecf.mix.replay), "vlqa": (qa, cfg.ecf.mix.vlqa)}


def train(cfg: DictConfig, ctx: RunContext, iteration: int, path: Path) -> None:
    policy = build_policy(resolved_dict(cfg.policy), str(sft.artifact(cfg, ctx)))
    pairs, extras = samples(cfg, ctx, iteration, policy)
    if not len(pairs):
        raise ValueError(f"{cfg.correction.name}: no correction pairs were collected; nothing to fine-tune on")
    train_set, counts = mixture(pairs, extras, train_seed(cfg))
    round_key = key(cfg, iteration)
    common = dict(logger=ctx.logger, ckpt_dir=ctx.cache_dir / "ecf-checkpoints" / config_hash(round_key),
                  resume=bool(cfg.ecf.resume), resume_option="ecf.resume")
    data = sft.data_options(cfg, policy, "ecf.data")
    if rank() != 0:  # data-parallel: this rank joins the training; rank 0 writes the artifact
        fit(policy, train_set, None, trainer(cfg), optim(cfg), data, **common)
        return
    probe = Subset(train_set, np.random.default_rng([train_seed(cfg), 7]).permutation(len(train_set))[: int(cfg.ecf.probe_samples)].tolist())
    before = probe_loss(policy, probe)
    with building(path, round_key) as tmp:
        policy = fit(policy, train_set, None, trainer(cfg), optim(cfg), data, save_dir=tmp, **common)
        after = probe_loss(policy, probe)
        report = {"round": iteration, "samples": counts, "probe_loss_before": before, "probe_loss_after": after}
        atomic_write_json(tmp / "ecf.json", report)
    ctx.logger.log_metrics({f"ecf/round{iteration}/probe_loss_before": before, f"ecf/round{iteration}/probe_loss_after": after})
    print_table(f"ECF round {iteration} ({cfg.correction.name})", ["samples / loss", "value"],
                [*counts.items(), ("probe loss before", before), ("probe loss after", after)])


def round_reports(cfg: DictConfig, ctx: RunContext) -> list[dict[str, Any]]:
    """Collection statistics and training report of every round (built when missing)."""
    reports = []
    for i in range(1, correction.strategy(cfg).iterations + 1):
        stats = json.loads((correction_artifact(cfg, ctx, i) / "stats.json").read_text())
        report = json.loads((artifact(cfg, ctx, i) / "ecf.json").read_text())
        reports.append({"stats": stats, "train": report})
    return reports
