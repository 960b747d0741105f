"""Supervised fine-tuning of a trainable policy on the demos (``task=sft``), with Lightning.

Samples are taken at the chunk boundaries of the demos with the configured memory strategy (or
whole episodes, for a policy that ``trains_on`` them); the policy is built with the train
instructions as tokenizer corpus, trained by ``decovln.pipeline.training.fit``, and its held-out houses
give the input ablation (``input_ablation.json``). Lightning checkpoints live in
``<cache>/sft-checkpoints/<hash>``, so a killed run resumes from its last one.
"""

from __future__ import annotations

import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import Subset

from decovln.core.actions import Action
from decovln.core.atomic import atomic_write_json
from decovln.core.bases import base_fingerprint
from decovln.core.distributed import rank
from decovln.core.entries import config_hash
from decovln.core.interfaces import POLICIES, TrainablePolicy
from decovln.core.progress import print_table
from decovln.pipeline.builders import memory_factory
from decovln.pipeline.cache import artifact_path, build_once, building
from decovln.pipeline.config import resolved_dict, seed_key, train_seed
from decovln.pipeline.graph import demos, encoder, episodes, selection
from decovln.pipeline.graph.demos import (
    ChunkSamples,
    EpisodeSamples,
    EpisodeStore,
    SequenceSamples,
    StoreMemo,
    cached_frame_features,
)
from decovln.pipeline.tasks import RunContext
from decovln.pipeline.training.fit import fit
from decovln.pipeline.training.held_out_ablation import input_ablation
from decovln.pipeline.training.strategy import data_parallel_size, trainer_options

ABLATION_FILE = "input_ablation.json"
TRAINING_OPTIONS = ("max_epochs", "max_steps", "precision", "accumulate_grad_batches", "gradient_clip_val")


def is_trainable(cfg: DictConfig) -> bool:
    return issubclass(POLICIES.get(cfg.policy.name), TrainablePolicy)


def key(cfg: DictConfig) -> dict[str, Any]:
    """Demos, memory, the policy's options as it keys them (``TrainablePolicy.key_options``), the SFT
    options (``sequence_batch_size`` for a policy that trains on sequences, ``select_episodes`` and
    the selection's rollout options only when it selects), the
    trainer options that change the weights (``trainer_key``), the seeds; and the packaged base the policy starts from
    (``policy.pretrained=base:<name>``), by its own key."""
    trainer = trainer_key(trainer_options(cfg.trainer))
    options, cls = resolved_dict(cfg.policy), POLICIES.get(cfg.policy.name)
    policy = cls.key_options(options)
    sft = {k: v for k, v in resolved_dict(cfg.sft).items() if k != "resume"}
    if not cls.trains_sequences(options):
        sft.pop("sequence_batch_size", None)
    out = {"demos": demos.key(cfg), "memory": resolved_dict(cfg.memory), "policy": policy,
           "sft": sft, "trainer": trainer, **seed_key(cfg)}
    if selection.selects(cfg):
        out["selection"] = selection.key(cfg)
    else:  # no selection: keys as before the option existed
        sft.pop("select_episodes", None)
    base = base_fingerprint(cfg.policy.get("pretrained"))
    return out if base is None else {**out, "base": base}


def trainer_key(options: dict[str, Any]) -> dict[str, Any]:
    """The trainer options that change the weights and, for a data-parallel fit, its process count
    (the global batch is the per-process batch times it; one process: keys as before it counted)."""
    out = {k: v for k, v in options.items() if k in TRAINING_OPTIONS}
    processes = data_parallel_size(options)
    return {**out, "data_parallel": processes} if processes > 1 else out


def path(cfg: DictConfig, ctx: RunContext) -> Path:
    """Where the SFT artifact of ``cfg`` lives (complete or not)."""
    return artifact_path(ctx.cache_dir, "sft", key(cfg))


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    target = path(cfg, ctx)
    return build_once(target, lambda: train(cfg, ctx, target), collective=True)


Samples = ChunkSamples | EpisodeSamples | SequenceSamples


REPLAYED = StoreMemo(capacity=2)
"""Replayed samples kept in the process: the ECF of a VLM row replays the demos its SFT replayed."""


def chunk_samples(cfg: DictConfig, ctx: RunContext, store_dir: Path, policy: TrainablePolicy | None = None) -> Samples:
    """The SFT samples of the demos in ``store_dir``: chunk decisions, whole episodes for a policy
    that ``trains_on`` them, or stream-packed sequences (every step a decision) for one that trains
    on sequences. With ``sft.optim.freeze_vision`` (always, for episodes) and a policy
    that caches frame features, every frame goes through its frame encoder once, here, instead of
    at every step. Replayed samples (the memory's selection at every sample step) are kept in
    ``REPLAYED`` for the next call with the same demos, memory, text encoder and features."""
    store = EpisodeStore(store_dir)
    if policy is not None and policy.trains_on == "episodes":
        features = cached_frame_features(policy, store)
        if features is None:
            raise ValueError(f"policy {type(policy).__name__} trains on episodes but gives no frame_features")
        return EpisodeSamples(store, features)
    features = None
    if policy is not None and bool(cfg.sft.optim.freeze_vision):
        features = cached_frame_features(policy, store)
    sequences = policy is not None and policy.trains_on == "sequences"
    memory_cfg = resolved_dict(cfg.memory)
    memory = memory_factory(memory_cfg)
    options = {"memory": memory_cfg, "encoder": encoder.key(cfg), "sequences": sequences,
               "inflection_weight": float(cfg.sft.inflection_weight), "stride": None if sequences else int(cfg.sft.sample_stride)}

    def replay() -> Samples:
        text_encoder = encoder.loader(cfg, ctx)()
        encode = lambda t: text_encoder.encode_texts([t])[0]  # noqa: E731
        if sequences:
            return SequenceSamples(store, memory, encode, inflection_weight=options["inflection_weight"], features=features)
        return ChunkSamples(store, memory, encode, inflection_weight=options["inflection_weight"],
                            stride=options["stride"], features=features)

    # the features by identity: FRAME_FEATURES hands the same object to a policy of the same frame
    # encoder, and the kept samples hold it, so its id names no other features meanwhile
    key = config_hash({**options, "features": None if features is None else id(features)})
    return REPLAYED.get(store, key, replay)


def split_by_scene(samples: Samples, val_fraction: float) -> tuple[Subset, Subset]:
    """Hold out whole houses: ``val_fraction`` of the demos' scenes (at least one when there are
    two or more), spread evenly over the sorted scene ids, so validation is on unseen houses."""
    scenes = sorted(set(samples.scenes))
    n_val = max(1, int(round(len(scenes) * val_fraction))) if len(scenes) > 1 and val_fraction > 0 else 0
    held = {scenes[int(i)] for i in np.linspace(0, len(scenes) - 1, n_val).round()} if n_val else set()
    train = [i for i, s in enumerate(samples.index) if samples.scenes[s.episode] not in held]
    val = [i for i, s in enumerate(samples.index) if samples.scenes[s.episode] in held]
    return Subset(samples, train), Subset(samples, val)


def majority_baseline(samples: Samples, train: Subset, val: Subset) -> dict[str, float]:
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
    source = encoder.loader(cfg, ctx)().vision_checkpoint()
    if source is None:
        raise ValueError(
            f"policy.vision_init=encoder: encoder {cfg.encoder.name!r} has no transformers image tower to start "
            "from; valid: an encoder that has one (tiny_clip, hf), a checkpoint path or hub name, or null"
        )
    return {"vision_init": source}


def train(cfg: DictConfig, ctx: RunContext, target: Path) -> None:
    corpus = [e.instruction.instruction_text for e in episodes.for_split(cfg, ctx, "train")]
    policy = POLICIES.build(cfg.policy, corpus=corpus, **vision_source(cfg, ctx))
    if not isinstance(policy, TrainablePolicy):
        raise ValueError(f"policy {cfg.policy.name!r} is not trainable; task=sft needs e.g. policy=vlm")
    samples = chunk_samples(cfg, ctx, demos.artifact(cfg, ctx), policy)
    train_set, val = split_by_scene(samples, float(cfg.sft.val_fraction))
    decisions = [d for i in train_set.indices for d in samples.decisions(i)]
    stops = sum(Action.STOP in d for d in decisions) / max(1, len(decisions))
    print(f"sft: {len(train_set)} train / {len(val)} val samples (val: unseen houses; {len(decisions)} train decisions), memory={cfg.memory.name}, "
          f"{stops:.1%} of train decisions end with STOP")
    ckpt_dir = ctx.cache_dir / "sft-checkpoints" / config_hash(key(cfg))
    data = data_options(cfg, policy)
    common = dict(logger=ctx.logger, ckpt_dir=ckpt_dir, resume=bool(cfg.sft.resume), resume_option="sft.resume")
    if rank() != 0:  # data-parallel: this rank joins the training; rank 0 writes the artifact
        fit(policy, train_set, val, cfg.trainer, cfg.sft.optim, data, **common)
        return
    with building(target, key(cfg)) as tmp:
        if selection.selects(cfg) and len(val):
            policy = fit_and_select(cfg, ctx, policy, samples, train_set, val, data, common, tmp)
        else:
            policy = fit(policy, train_set, val, cfg.trainer, cfg.sft.optim, data, save_dir=tmp, **common)
        if len(val):
            report = {**input_ablation(policy, val), "majority chunk (baseline)": majority_baseline(samples, train_set, val)}
            atomic_write_json(tmp / ABLATION_FILE, report)
            report_ablation(report, ctx)


def fit_and_select(cfg: DictConfig, ctx: RunContext, policy: TrainablePolicy, samples: Samples, train_set: Subset,
                   val: Subset, data: dict[str, Any], common: dict[str, Any], tmp: Path) -> TrainablePolicy:
    """Fine-tune, then keep in ``tmp`` whichever of the starting and the fine-tuned weights succeeds
    more often on the held-out houses (``decovln.pipeline.graph.selection``); returns the policy kept."""
    heldout = selection.heldout_episodes(cfg, ctx, samples, val)
    with tempfile.TemporaryDirectory(dir=ctx.cache_dir, prefix=".sft-start-") as start:
        policy.save(start)
        policy = fit(policy, train_set, val, cfg.trainer, cfg.sft.optim, data, save_dir=tmp, **common)
        scores = selection.success_rates(cfg, ctx, dict(zip(selection.CANDIDATES, (Path(start), tmp))), heldout)
        kept = selection.choose(scores)
        if kept == selection.CANDIDATES[0]:
            policy = type(policy).load(start)
            policy.save(tmp)
    selection.record(tmp, scores, kept, heldout, ctx)
    return policy


def data_options(cfg: DictConfig, policy: TrainablePolicy, data: str = "sft.data") -> dict[str, Any]:
    """The data options of a fit (the config node named ``data``) with the run's seed; a policy that
    trains on stream-packed sequences batches ``sft.sequence_batch_size`` episodes, at least the
    policy's ``min_batch_size``."""
    out = {**resolved_dict(OmegaConf.select(cfg, data)), "seed": train_seed(cfg)}
    option = f"{data}.batch_size"
    if policy.trains_on == "sequences":
        out["batch_size"], option = int(cfg.sft.sequence_batch_size), "sft.sequence_batch_size"
    if out.get("batch_size", policy.min_batch_size) < policy.min_batch_size:
        raise ValueError(f"{option}={out['batch_size']}: policy '{cfg.policy.name}' as configured needs batches of "
                         f">= {policy.min_batch_size} samples (its loss compares the samples of a batch)")
    return out


def report_ablation(report: dict[str, dict[str, float]], ctx: RunContext) -> None:
    """Print and log the held-out input ablation (``decovln.pipeline.training.held_out_ablation``)."""
    columns = ["loss", "chunk_accuracy"]
    rows = [[name, *[r.get(c, float("nan")) for c in columns]] for name, r in report.items()]
    print_table("sft: held-out houses, inputs ablated", ["inputs", *[c.replace("_", " ") for c in columns]], rows)
    ctx.logger.log_table("sft_input_ablation", ["inputs", *columns], rows)
