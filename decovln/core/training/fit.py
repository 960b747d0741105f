"""``fit``: train a ``TrainablePolicy`` with Lightning from config nodes; resumable, DDP-ready."""

from __future__ import annotations

import logging
import os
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

from decovln.core.config import resolved_dict
from decovln.core.interfaces import TrainablePolicy
from decovln.core.loggers import RunLogger
from decovln.core.training.data import PolicyDataModule
from decovln.core.training.module import OptimConfig, PolicyModule

DATA_OPTIONS = ("batch_size", "num_workers", "augment", "seed")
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
    """Fine-tune ``policy`` in place and return it.

    ``cfg_trainer``: ``lightning.Trainer`` options (``conf/trainer``); ``cfg_optim``: ``OptimConfig``
    fields; ``cfg_data``: ``batch_size``, ``num_workers``, ``augment``, ``seed``. Checkpoints (the
    latest and ``last.ckpt``) go to ``ckpt_dir``; ``resume`` continues from ``last.ckpt`` there when it
    exists; an unreadable one is moved aside with a warning (``resume_option`` names the option that
    turns resuming off) and training starts over. ``save_dir``: global rank 0 writes
    ``policy.save(save_dir)`` after training.
    """
    data = resolved_dict(cfg_data)
    unknown = sorted(set(data) - set(DATA_OPTIONS))
    if unknown:
        raise ValueError(f"data: unknown option(s) {', '.join(unknown)}; valid: {', '.join(DATA_OPTIONS)}")
    datamodule = PolicyDataModule(train_dataset, val_dataset, policy.collate, **data)
    module = PolicyModule(policy, OptimConfig.from_mapping(resolved_dict(cfg_optim)))
    ckpt_dir = Path(ckpt_dir)
    checkpoint = ModelCheckpoint(dirpath=ckpt_dir, filename="{epoch}-{step}", save_last=True)
    trainer = L.Trainer(
        **resolved_dict(cfg_trainer),
        logger=logger.lightning() if isinstance(logger, RunLogger) else logger,
        callbacks=[checkpoint],
        default_root_dir=str(ckpt_dir),
    )
    last = ckpt_dir / "last.ckpt"
    if resume and last.exists():
        set_aside_unreadable(last, resume_option)
    trainer.fit(module, datamodule=datamodule, ckpt_path=str(last) if resume and last.exists() else None)
    if save_dir is not None:
        if trainer.is_global_zero:
            policy.save(save_dir)
        trainer.strategy.barrier()
    policy.model.eval()
    return policy


def checkpoint_problem(path: Path) -> str | None:
    """Why ``path`` is not a whole torch checkpoint (a zip whose members' CRCs match; a killed save
    leaves it cut short), or ``None``."""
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
