"""Structured-config schema of the framework's own options (Hydra ConfigStore).

The schema types the top-level keys, so a mistyped key (``sed=1``) or value (``seed=abc``) fails
at composition with a message naming it. Plugin nodes are typed per plugin by the registry, which
rejects unknown options when the plugin is built.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Optional

from hydra import compose, initialize_config_module
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import II, MISSING, DictConfig, OmegaConf

from decovln.pipeline.report.spec import ReportConfig

SCALES = ("smoke", "small", "medium", "paper")
CONFIG_MODULE = "decovln.conf"
"""The package holding ``config.yaml`` and the groups (``pkg://decovln.conf``)."""


@dataclass
class PathsConfig:
    runs: str = "runs"
    cache: str = "${paths.runs}/cache"


@dataclass
class DecoVLNConfig:
    seed: int = 0  # the world: houses, episodes, encoder, demos
    train_seed: int = II("seed")  # what training and correction draw (initialisation, sample order, correction rollouts)
    experiment_name: str = "default"
    scale_name: str = MISSING
    sweep: Optional[str] = None  # task=report: the sweep directory to tabulate
    paths: PathsConfig = field(default_factory=PathsConfig)
    report: ReportConfig = field(default_factory=ReportConfig)  # an experiment's table (pipeline/report/spec.py)
    task: Any = MISSING
    simulator: Any = MISSING
    dataset: Any = MISSING
    encoder: Any = MISSING
    memory: Any = MISSING
    policy: Any = MISSING
    expert: Any = MISSING
    correction: Any = MISSING
    logger: Any = MISSING
    trainer: Any = MISSING
    plan: Any = MISSING
    collect: Any = MISSING
    sft: Any = MISSING
    eval: Any = MISSING
    ecf: Any = MISSING
    serve: Any = MISSING
    robot: Any = MISSING


def register_configs() -> None:
    ConfigStore.instance().store(name="decovln_schema", node=DecoVLNConfig)


def validate(cfg: Any) -> None:
    """Checks the schema types cannot express; raises ``ValueError`` naming the option."""
    if cfg.scale_name not in SCALES:
        raise ValueError(f"scale_name={cfg.scale_name!r}: valid scales are {', '.join(SCALES)}")


def resolved_dict(node: Mapping[str, Any] | DictConfig | None) -> dict[str, Any]:
    """A config node as a plain, resolved dict (``{}`` for ``None``), e.g. to pickle into workers."""
    if isinstance(node, DictConfig):
        return OmegaConf.to_container(node, resolve=True)
    return dict(node or {})


def train_seed(cfg: DictConfig) -> int:
    """The seed of what training and correction draw (``train_seed``, by default ``seed``)."""
    return int(cfg.get("train_seed", cfg.seed))


def seed_key(cfg: DictConfig) -> dict[str, int]:
    """The seeds an artifact of training or correction depends on, for its cache key: ``seed``, and
    ``train_seed`` only when it differs (so the keys of runs with one seed stay as they were)."""
    out = {"seed": int(cfg.seed)}
    if train_seed(cfg) != out["seed"]:
        out["train_seed"] = train_seed(cfg)
    return out


def compose_option(cfg: DictConfig, group: str, option: str) -> DictConfig:
    """The node of ``group=option`` as its yaml composes in this run (its overrides and scale; the
    run's own settings of ``group`` dropped), e.g. a baseline memory strategy beside ``cfg.memory``."""
    if HydraConfig.initialized():
        overrides = list(HydraConfig.get().overrides.task)
    else:
        overrides = [f"scale={cfg.scale_name}", f"seed={cfg.seed}"]
    overrides = [o for o in overrides if not _sets_group(o, group)] + [f"{group}={option}"]
    return compose_config(overrides)[group]


def compose_config(overrides: list[str]) -> DictConfig:
    """``config.yaml`` composed with ``overrides`` (inside a running app or outside one)."""
    if GlobalHydra.instance().is_initialized():
        return compose(config_name="config", overrides=overrides)
    with initialize_config_module(CONFIG_MODULE, version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def _sets_group(override: str, group: str) -> bool:
    key = override.lstrip("+~").split("=", 1)[0]
    return key == group or key.startswith(f"{group}.") or key.startswith(f"{group}@")
