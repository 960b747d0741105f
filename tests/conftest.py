"""Shared fixtures: compose the real Hydra config at any scale, isolated run dirs, no wandb uploads."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from decovln.pipeline.config import register_configs

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("WANDB_SILENT", "true")

REPO = Path(__file__).resolve().parent.parent
CONF_DIR = REPO / "decovln" / "conf"


def compose_config(overrides: Sequence[str] = (), runs_dir: str | Path | None = None,
                   hydra: bool = False) -> DictConfig:
    """Compose ``conf/config.yaml`` as ``python -m decovln`` would, with ``overrides`` (and with
    ``hydra``, its ``hydra`` node: sweeper, callbacks, launcher)."""
    register_configs()
    extra = [f"paths.runs={runs_dir}"] if runs_dir is not None else []
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=[*extra, *overrides], return_hydra_config=hydra)


@pytest.fixture
def make_cfg(tmp_path: Path) -> Callable[..., DictConfig]:
    """``make_cfg("scale=smoke", "memory=uniform")`` composes with runs under ``tmp_path``."""

    def _make(*overrides: str) -> DictConfig:
        return compose_config(["scale=smoke", "logger=none", *overrides], runs_dir=tmp_path / "runs")

    return _make
