"""``fit``: train a ``TrainablePolicy`` with Lightning from config nodes; resumable, on one process or
data-parallel (DDP or FSDP, ``decovln.pipeline.training.strategy``)."""

from __future__ import annotations

import logging
import os
import tempfile
import time
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig
from torch.utils.data import Dataset

from decovln.core.interfaces import TrainablePolicy
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.loggers import RunLogger
from decovln.pipeline.training.data import PolicyDataModule
from decovln.pipeline.training.module import OptimConfig, PolicyModule
from decovln.pipeline.training.strategy import (
    full_state_dict,
    is_mixed,
    is_sharded,
    lightning_options,
    trainer_options,
)

DATA_OPTIONS = ("batch_size", "num_workers", "augment", "seed")
SHARDED_METADATA = "meta.pt"  # written by rank 0 after every rank's shard (Lightning's ModelParallelStrategy)
log = logging.getLogger(__name__)


class _NoAdvertisement(logging.Filter):
    """Drop Lightning's tip to install its cloud logger (every ``Trainer`` prints it): our loggers
    are chosen by ``logger=``; Lightning's other messages pass."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "litlogger" not in record.getMessage()


logging.getLogger("lightning.pytorch.utilities.rank_zero").addFilter(_NoAdvertisement())


def fit(
    policy: TrainablePolicy,
    train_dataset: Dataset,
    val_dataset: Dataset | None,
    cfg_trainer: Mapping[str, Any] | DictConfig,
    cfg_optim: Mapping[str, Any] | DictConfig | None = None,
    cfg_data: Mapping[str, Any] | DictConfig | None = None,
    logger: RunLogger | Any = False,
    ckpt_dir: str | Path = "checkpoints",
    resume: bool = False,
    save_dir: str | Path | None = None,
    resume_option: str = "resume",
) -> TrainablePolicy:
    """Fine-tune ``policy`` and return it.

    ``cfg_trainer``: ``lightning.Trainer`` options (``conf/trainer``, through
    ``decovln.pipeline.training.strategy``); ``cfg_optim``: ``OptimConfig`` fields; ``cfg_data``:
    ``batch_size`` (per process), ``num_workers``, ``augment``, ``seed``. Checkpoints (the latest and
    ``last.ckpt``; folders of shards under ``strategy: fsdp``) go to ``ckpt_dir``; ``resume``
    continues from ``last.ckpt`` there when it exists; an unreadable one is moved aside with a
    warning (``resume_option`` names the option that turns resuming off) and training starts over.
    ``save_dir``: global rank 0 writes ``policy.save(save_dir)`` after training. The policy is
    trained in place, except under ``strategy: fsdp``: its sharded model is gathered to rank 0, which
    returns a policy loaded from the saved weights (the other ranks return the sharded one).
    """
    data = resolved_dict(cfg_data)
    unknown = sorted(set(data) - set(DATA_OPTIONS))
    if unknown:
        raise ValueError(f"data: unknown option(s) {', '.join(unknown)}; valid: {', '.join(DATA_OPTIONS)}")
    options = trainer_options(cfg_trainer)
    datamodule = PolicyDataModule(train_dataset, val_dataset, policy.collate, **data)
    sharded, checkpointing = is_sharded(options), bool(options.get("activation_checkpointing", False))
    module = PolicyModule(policy, OptimConfig.from_mapping(resolved_dict(cfg_optim)), sharded=sharded,
                          checkpointing=checkpointing, precision=str(options.get("precision", "32-true")))
    ckpt_dir = Path(ckpt_dir)
    checkpoint = ModelCheckpoint(dirpath=ckpt_dir, filename="{epoch}-{step}", save_last=True)
    trainer = L.Trainer(
        **lightning_options(options),
        logger=logger.lightning() if isinstance(logger, RunLogger) else logger,
        callbacks=[checkpoint],
        default_root_dir=str(ckpt_dir),
    )
    last = ckpt_dir / "last.ckpt"
    if resume and last.exists():
        set_aside_unreadable(last, resume_option)
    dtype = next(policy.model.parameters()).dtype
    master = is_mixed(options) and dtype != torch.float32  # mixed precision trains a float32 master copy
    if master:
        policy.model.to(torch.float32)
    trainer.fit(module, datamodule=datamodule, ckpt_path=str(last) if resume and last.exists() else None)
    if checkpointing:
        policy.checkpoint_activations(False)
    if sharded:
        return gathered(policy, trainer, save_dir)
    if master:
        policy.model.to(dtype)
    if save_dir is not None and trainer.is_global_zero:
        policy.save(save_dir)
    trainer.strategy.barrier()  # every rank: only rank 0 has a save_dir in a data-parallel fit
    policy.model.eval()
    return policy


def gathered(policy: TrainablePolicy, trainer: L.Trainer, save_dir: str | Path | None) -> TrainablePolicy:
    """After a sharded fit: the whole weights gathered to rank 0, saved there (to ``save_dir``, or a
    temporary folder) and loaded back as an unsharded policy in eval mode; the other ranks' policy."""
    weights = full_state_dict(policy.model)
    if not trainer.is_global_zero:
        trainer.strategy.barrier()
        return policy
    with tempfile.TemporaryDirectory(prefix=".fsdp-gathered-") as scratch:
        target = Path(save_dir) if save_dir is not None else Path(scratch)
        policy.save(target, state_dict=weights)
        del weights
        unsharded = type(policy).load(target)
    trainer.strategy.barrier()
    unsharded.model.eval()
    return unsharded


def checkpoint_problem(path: Path) -> str | None:
    """Why ``path`` is not a whole torch checkpoint (a zip whose members' CRCs match; a killed save
    leaves it cut short; a sharded checkpoint's folder gets its metadata file last), or ``None``."""
    if path.is_dir():
        return None if (path / SHARDED_METADATA).is_file() else f"a sharded checkpoint without its {SHARDED_METADATA}"
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (OSError, zipfile.BadZipFile) as exc:
        return f"{type(exc).__name__}: {exc}"
    return None if bad is None else f"member {bad} is corrupt"


def set_aside_unreadable(path: Path, resume_option: str) -> Path | None:
    """Rename an unreadable checkpoint to ``<name>.unreadable-<time>`` beside it, with a warning, so
    that training starts over instead of failing on every rerun; the new name, or ``None`` when
    ``path`` is whole."""
    problem = checkpoint_problem(path)
    if problem is None:
        return None
    aside = path.with_name(f"{path.name}.unreadable-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        os.replace(path, aside)
    except FileNotFoundError:  # another rank moved it first
        pass
    log.warning("%s: cannot be read (%s); moved to %s and training starts from the beginning "
                "(%s=false never resumes)", path, problem, aside.name, resume_option)
    return aside


@torch.no_grad()
def score_samples(policy: TrainablePolicy, samples: Dataset | Sequence, batch_size: int = 8) -> dict[str, float]:
    """Sample-weighted mean ``loss`` and ``chunk_accuracy`` of ``policy`` on ``samples`` (no
    augmentation), in eval mode, batches moved to the model's device."""
    policy.model.eval()
    device = policy.device
    loss = accuracy = 0.0
    for start in range(0, len(samples), batch_size):
        batch = [samples[i] for i in range(start, min(len(samples), start + batch_size))]
        l, a = policy.loss({k: v.to(device) for k, v in policy.collate(batch).items()})
        loss, accuracy = loss + float(l) * len(batch), accuracy + float(a) * len(batch)
    count = max(1, len(samples))
    return {"loss": loss / count, "chunk_accuracy": accuracy / count}
