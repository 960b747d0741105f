"""The pretrained image-text encoder (``task=pretrain_encoder``): caption contrast on the train houses."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from decovln.core.encoders import encoder_key, ensure_encoder, load_encoder_from
from decovln.core.tasks import RunContext


def key(cfg: DictConfig) -> dict[str, Any]:
    return encoder_key(cfg)


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    return ensure_encoder(cfg, ctx.cache_dir, ctx.logger)


def loader(cfg: DictConfig, ctx: RunContext) -> functools.partial:
    """A picklable loader of the pretrained encoder (trained now if it is not cached)."""
    return functools.partial(load_encoder_from, str(artifact(cfg, ctx)))
