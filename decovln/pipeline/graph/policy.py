"""The policy an evaluation or a server runs: ``eval.checkpoint``, else the ECF artifact (with a
``correction``), else the SFT artifact; a policy that does not train has no artifact."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph import ecf, sft
from decovln.pipeline.tasks import RunContext


def key(cfg: DictConfig) -> Any:
    if cfg.eval.checkpoint is not None:
        return {"checkpoint": str(Path(cfg.eval.checkpoint).resolve())}
    if not sft.is_trainable(cfg):
        return resolved_dict(cfg.policy)
    return ecf.key(cfg) if cfg.correction.name != "none" else sft.key(cfg)


def artifact(cfg: DictConfig, ctx: RunContext) -> str | None:
    """The folder the policy loads from (built when missing); ``None`` for a policy without one."""
    if cfg.eval.checkpoint is not None:
        return str(cfg.eval.checkpoint)
    if not sft.is_trainable(cfg):
        return None
    return str(ecf.artifact(cfg, ctx) if cfg.correction.name != "none" else sft.artifact(cfg, ctx))
