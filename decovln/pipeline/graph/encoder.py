"""The pretrained image-text encoder (``task=pretrain_encoder``): caption contrast on the train houses.

``load_encoder(cfg)`` is what later stages call. Every encoder has an artifact
``<cache>/encoder/<hash>`` (``ensure_encoder``), the hash covering the encoder, simulator and dataset
configs and the seed: a ``TrainableEncoder`` (tiny_clip) is pretrained into it when missing
(``decovln.pipeline.training.encoder``: the pairs, the training, retrieval and the depth probe); for
a hub encoder it holds just the config. ``load_encoder_from(path)`` rebuilds the encoder from it alone.
"""

from __future__ import annotations

import functools
import json
import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig

from decovln.core.atomic import atomic_write_json
from decovln.core.entries import COMPLETE_MARKER, is_complete
from decovln.core.interfaces import ENCODERS, SIMULATORS, Encoder, TrainableEncoder
from decovln.core.progress import console
from decovln.pipeline.cache import artifact_lock, artifact_path, build_once, building, load_error
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph.episodes import dataset_key, load_episodes, simulator_key
from decovln.pipeline.loggers import RunLogger
from decovln.pipeline.tasks import RunContext
from decovln.pipeline.training.encoder import depth_probe, render_caption_pairs, retrieval, train_encoder

STAGE = "encoder"


def key(cfg: DictConfig) -> dict[str, Any]:
    """The config that determines a pretrained encoder."""
    return {
        "encoder": resolved_dict(cfg.encoder),
        "simulator": simulator_key(cfg),
        "dataset": dataset_key(cfg),
        "seed": cfg.seed,
    }


def encoder_artifact(cfg: DictConfig, cache_dir: str | Path | None = None) -> Path:
    return artifact_path(cache_dir if cache_dir is not None else cfg.paths.cache, STAGE, key(cfg))


def pretrain_encoder(cfg: DictConfig, path: Path, logger: RunLogger | None = None,
                     cache_dir: str | Path | None = None) -> dict[str, Any]:
    """Render pairs, train the tokenizer (captions and the cached train instructions) and the model,
    measure retrieval (and the depth probe of an encoder with ``patch_features``), save all into ``path``."""
    encoder = ENCODERS.build(cfg.encoder)
    if not isinstance(encoder, TrainableEncoder):
        raise TypeError(f"encoder {cfg.encoder.name!r} is not trainable here; only load_encoder it")
    opts = encoder.pretrain_options
    torch.set_num_threads(max(1, int(opts["num_threads"])))
    simulator = SIMULATORS.build(cfg.simulator)
    pair_opts = dict(seed=int(cfg.seed), min_fraction=opts["min_object_fraction"], max_objects=opts["max_objects"])
    train_images, train_captions, train_depth = render_caption_pairs(
        simulator, "train", opts["frames_per_scene"], **pair_opts)
    val_images, val_captions, val_depth = render_caption_pairs(
        simulator, "val_unseen", opts["val_frames_per_scene"], **pair_opts)
    simulator.close()
    cached = load_episodes(cfg, "train", cache_dir if cache_dir is not None else cfg.paths.cache)
    instructions = [e.instruction.instruction_text for e in cached]
    encoder.prepare([*train_captions, *instructions])

    def probe() -> dict[str, float] | None:
        if not hasattr(encoder, "patch_features"):
            return None
        return depth_probe(encoder, train_images, train_depth, val_images, val_depth,
                           cells=getattr(encoder, "depth_cells", 1))

    before, probe_before = retrieval(encoder, val_images, val_captions), probe()
    start = time.perf_counter()
    losses = train_encoder(encoder, train_images, train_captions, int(cfg.seed), logger, depth=train_depth)
    seconds = time.perf_counter() - start
    after = retrieval(encoder, val_images, val_captions)
    report = {
        "train_pairs": len(train_captions), "train_captions": len(set(train_captions)),
        "val_frames": len(val_captions), "train_seconds": seconds, "loss_first_epoch": losses[0],
        "loss_last_epoch": losses[-1], "untrained": before, "trained": after,
    }
    if probe_before is not None:
        report["depth_probe"] = {"untrained": probe_before, "trained": probe()}
    with building(path, key(cfg)) as tmp:
        encoder.save(tmp)
        atomic_write_json(tmp / "report.json", report)
    return report


def ensure_encoder(cfg: DictConfig, cache_dir: str | Path | None = None, logger: RunLogger | None = None) -> Path:
    """The encoder artifact of ``cfg``, made if missing: a trainable encoder is pretrained into it; for
    any other encoder it holds only the config (``_complete.json``), so every encoder loads by path."""
    path = encoder_artifact(cfg, cache_dir)

    def build() -> None:
        if isinstance(ENCODERS.build(cfg.encoder), TrainableEncoder):
            console.print(f"[bold]encoder[/bold] {cfg.encoder.name}: no artifact at {path}, pretraining it")
            pretrain_encoder(cfg, path, logger, cache_dir)
        else:
            with building(path, key(cfg)):
                pass

    return build_once(path, build)


def load_encoder_from(path: str | Path) -> Encoder:
    """The encoder of an artifact made by ``ensure_encoder`` (picklable as a partial for workers)."""
    path = Path(path)
    if not is_complete(path):
        raise FileNotFoundError(
            f"no encoder artifact at {path}: run task=pretrain_encoder or call "
            f"decovln.pipeline.graph.encoder.ensure_encoder(cfg) first"
        )
    encoder = ENCODERS.build(json.loads((path / COMPLETE_MARKER).read_text())["key"]["encoder"])
    if isinstance(encoder, TrainableEncoder):
        try:
            encoder.load(path)
        except (OSError, RuntimeError, ValueError, KeyError) as exc:
            raise load_error(path, exc, f"delete the cache entry {path} to pretrain it again") from None
    return encoder


def load_encoder(cfg: DictConfig, cache_dir: str | Path | None = None, logger: RunLogger | None = None) -> Encoder:
    """The configured encoder, ready to use (a trainable one trained once and cached)."""
    return load_encoder_from(ensure_encoder(cfg, cache_dir, logger))


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    return ensure_encoder(cfg, ctx.cache_dir, ctx.logger)


def loader(cfg: DictConfig, ctx: RunContext) -> functools.partial:
    """A picklable loader of the pretrained encoder (trained now if it is not cached)."""
    return functools.partial(load_encoder_from, str(artifact(cfg, ctx)))


def report(cfg: DictConfig, ctx: RunContext, force: bool = False) -> dict[str, Any]:
    """The pretraining report of ``cfg``'s trainable encoder (its artifact's ``report.json``): trained
    once per config hash; with ``force`` trained again, under the entry's lock."""
    path = encoder_artifact(cfg, ctx.cache_dir)
    if is_complete(path) and not force:
        console.print(f"encoder artifact exists: {path} (task.force=true retrains)")
        return json.loads((path / "report.json").read_text())
    with artifact_lock(path):
        return pretrain_encoder(cfg, path, ctx.logger)
