"""``task=sft``: supervised fine-tuning of a trainable policy on expert demos (Lightning).

Samples are taken at chunk boundaries of the demos with the configured memory strategy; the policy
is built from its config with the train instructions as tokenizer corpus, trained with
``decovln.core.training.fit`` and saved into the ``sft`` artifact. Lightning checkpoints live in
``<cache>/sft-checkpoints/<hash>`` so a killed run resumes from its last one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from collections import Counter

import numpy as np
from omegaconf import DictConfig
from torch.utils.data import Subset

from decovln.core.artifacts import atomic_write_json, building, config_hash, is_complete
from decovln.core.components import memory_factory
from decovln.core.config import plain
from decovln.core.actions import Action
from decovln.core.demos import ChunkSamples, EpisodeSamples, EpisodeStore, cached_frame_features
from decovln.core.interfaces import POLICIES, TrainablePolicy
from decovln.core.pipeline import demos_artifact, encoder_loader, episodes_for, sft_artifact, sft_key, sft_path
from decovln.core.progress import print_table
from decovln.core.tasks import TASKS, RunContext
from decovln.core.training import fit
from decovln.core.training.ablation import input_ablation

ABLATION_FILE = "input_ablation.json"


def chunk_samples(cfg: DictConfig, ctx: RunContext, demos: Path, policy: TrainablePolicy | None = None) -> ChunkSamples | EpisodeSamples:
    """The SFT samples of ``demos``: chunk decisions, or whole episodes for a policy that
    ``trains_on`` them. With ``sft.optim.freeze_vision`` (always, for episodes) and a policy that
    caches frame features, every frame goes through its frame encoder once, here, instead of at
    every step."""
    store = EpisodeStore(demos)
    if policy is not None and policy.trains_on == "episodes":
        features = cached_frame_features(policy, store)
        if features is None:
            raise ValueError(f"policy {type(policy).__name__} trains on episodes but gives no frame_features")
        return EpisodeSamples(store, features)
    encoder = encoder_loader(cfg, ctx)()
    features = None
    if policy is not None and bool(cfg.sft.optim.freeze_vision):
        features = cached_frame_features(policy, store)
    return ChunkSamples(
        store, memory_factory(plain(cfg.memory)), lambda t: encoder.encode_texts([t])[0],
        inflection_weight=float(cfg.sft.inflection_weight), stride=int(cfg.sft.sample_stride),
        features=features,
    )


def split_by_scene(samples: ChunkSamples | EpisodeSamples, val_fraction: float) -> tuple[Subset, Subset]:
    """Hold out whole houses: ``val_fraction`` of the demos' scenes (at least one when there are
    two or more), spread evenly over the sorted scene ids, so validation is on unseen houses."""
    scenes = sorted(set(samples.scenes))
    n_val = max(1, int(round(len(scenes) * val_fraction))) if len(scenes) > 1 and val_fraction > 0 else 0
    held = {scenes[int(i)] for i in np.linspace(0, len(scenes) - 1, n_val).round()} if n_val else set()
    train = [i for i, s in enumerate(samples.index) if samples.scenes[s.episode] not in held]
    val = [i for i, s in enumerate(samples.index) if samples.scenes[s.episode] in held]
    return Subset(samples, train), Subset(samples, val)


def majority_baseline(samples: ChunkSamples | EpisodeSamples, train: Subset, val: Subset) -> dict[str, float]:
    """Chunk and per-action accuracy on ``val`` of always answering the most common train decision
    (a chunk; one action for a policy that decides every step)."""
    targets = [d for i in train.indices for d in samples.decisions(i)]
    if not targets or not len(val):
        return {"chunk_accuracy": 0.0, "action_accuracy": 0.0}
    majority = Counter(targets).most_common(1)[0][0]
    held = [d for i in val.indices for d in samples.decisions(i)]
    chunk = sum(t == majority for t in held) / len(held)
    action = sum(sum(a == b for a, b in zip(t, majority)) for t in held) / max(1, sum(len(t) for t in held))
    return {"chunk_accuracy": chunk, "action_accuracy": action}


def vision_source(cfg: DictConfig, ctx: RunContext) -> dict[str, str]:
    """``policy.vision_init: encoder`` -> the pipeline encoder's image-tower checkpoint (a policy
    loaded from ``pretrained`` keeps its own tower)."""
    if cfg.policy.get("vision_init") != "encoder" or cfg.policy.get("pretrained") is not None:
        return {}
    source = encoder_loader(cfg, ctx)().vision_checkpoint()
    if source is None:
        raise ValueError(
            f"policy.vision_init=encoder: encoder {cfg.encoder.name!r} has no transformers image tower to start "
            "from; valid: an encoder that has one (tiny_clip, hf), a checkpoint path or hub name, or null"
        )
    return {"vision_init": source}


def train_sft(cfg: DictConfig, ctx: RunContext, path: Path) -> None:
    corpus = [e.instruction.instruction_text for e in episodes_for(cfg, ctx, "train")]
    policy = POLICIES.build(cfg.policy, corpus=corpus, **vision_source(cfg, ctx))
    if not isinstance(policy, TrainablePolicy):
        raise ValueError(f"policy {cfg.policy.name!r} is not trainable; task=sft needs e.g. policy=vlm")
    samples = chunk_samples(cfg, ctx, demos_artifact(cfg, ctx), policy)
    train, val = split_by_scene(samples, float(cfg.sft.val_fraction))
    decisions = [d for i in train.indices for d in samples.decisions(i)]
    stops = sum(Action.STOP in d for d in decisions) / max(1, len(decisions))
    print(f"sft: {len(train)} train / {len(val)} val samples (val: unseen houses), memory={cfg.memory.name}, "
          f"{stops:.1%} of train decisions end with STOP")
    ckpt_dir = ctx.cache_dir / "sft-checkpoints" / config_hash(sft_key(cfg))
    data = {**plain(cfg.sft.data), "seed": int(cfg.seed)}
    common = dict(logger=ctx.logger, ckpt_dir=ckpt_dir, resume=bool(cfg.sft.resume), resume_option="sft.resume")
    if int(os.environ.get("RANK", os.environ.get("LOCAL_RANK", 0))) != 0:  # ddp: rank 0 writes the artifact
        fit(policy, train, val, cfg.trainer, cfg.sft.optim, data, **common)
        return
    with building(path, sft_key(cfg)) as tmp:
        fit(policy, train, val, cfg.trainer, cfg.sft.optim, data, save_dir=tmp, **common)
        if len(val):
            report = {**input_ablation(policy, val), "majority chunk (baseline)": majority_baseline(samples, train, val)}
            atomic_write_json(tmp / ABLATION_FILE, report)
            report_ablation(report, ctx)


def report_ablation(report: dict[str, dict[str, float]], ctx: RunContext) -> None:
    """Print and log the held-out input ablation (``decovln.core.training.ablation``)."""
    columns = ["loss", "chunk_accuracy"]
    rows = [[name, *[r.get(c, float("nan")) for c in columns]] for name, r in report.items()]
    print_table("sft: held-out houses, inputs ablated", ["inputs", *[c.replace("_", " ") for c in columns]], rows)
    ctx.logger.log_table("sft_input_ablation", ["inputs", *columns], rows)


@TASKS.register("sft")
def sft(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    """Train (or find cached) and report the input ablation of the held-out demos."""
    fresh = not is_complete(sft_path(cfg, ctx))
    path = sft_artifact(cfg, ctx)
    print(f"sft checkpoint: {path}")
    report = path / ABLATION_FILE
    if not fresh and report.exists():  # a fresh run printed it when it trained
        report_ablation(json.loads(report.read_text()), ctx)
    return {"path": str(path)}
