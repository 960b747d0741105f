"""Start-up checks: every plugin node and stage option is validated before any stage does work.

A bad value (``memory.k=abc``, ``eval.shard=3/2``, ``dataset.invalid=maybe``) then fails in a second,
naming the option and the plugin it belongs to, instead of after minutes of episode generation and
encoder pretraining. Cheap plugins (memory, expert, correction) are built once, so their own checks
run; the others (simulator, dataset, encoder, policy) have their option names and simple types
checked against their constructor (``Registry.check``), since building them costs time or downloads.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from omegaconf import DictConfig

from decovln.core.interfaces import CORRECTIONS, DATASETS, ENCODERS, EXPERTS, POLICIES, SIMULATORS
from decovln.pipeline.builders import memory_factory
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.eval_ablation import check_ablation
from decovln.pipeline.graph.episodes import dataset_options, dataset_splits, invalid_policy
from decovln.pipeline.visualize import video_format

CHECKED = {"simulator": SIMULATORS, "encoder": ENCODERS, "policy": POLICIES}
BUILT = {"expert": EXPERTS, "correction": CORRECTIONS}
NO_PLUGIN = "none"  # correction=none: no correction stage, no plugin


def check_config(cfg: DictConfig) -> None:
    """Raise ``ValueError`` / ``RegistryError`` naming the first invalid option of ``cfg``."""
    for group, registry in CHECKED.items():
        if group in cfg:
            registry.check(resolved_dict(cfg[group]))
    if "dataset" in cfg:
        invalid_policy(cfg)
        dataset_splits(cfg)
        DATASETS.check(dataset_options(cfg))
    if "memory" in cfg:
        memory_factory(resolved_dict(cfg.memory))
    for group, registry in BUILT.items():
        if group in cfg and cfg[group].get("name") != NO_PLUGIN:
            registry.check(resolved_dict(cfg[group]))
            registry.build(resolved_dict(cfg[group]))
    if "trainer" in cfg:
        trainer = resolved_dict(cfg.trainer)
        check_trainer(trainer, "trainer")
        if "ecf" in cfg and cfg.ecf.get("trainer"):
            check_trainer({**trainer, **resolved_dict(cfg.ecf.trainer)}, "ecf.trainer")
    if "eval" in cfg:
        from decovln.pipeline.graph.eval import parse_shard

        parse_shard(cfg.eval.shard)
        video_format(cfg.eval.get("video"))
        check_ablation(cfg.eval.get("ablate"))


def check_trainer(options: Mapping[str, Any], path: str) -> None:
    """Lightning's length options, named by ``path``: ``max_epochs`` >= 1, or -1 for no epoch limit
    (Lightning's meaning: training then stops at ``max_steps``, which must be set, as the learning-rate
    schedule spans the steps); ``max_steps`` >= 1, or -1 for no step limit; ``accumulate_grad_batches``
    and ``log_every_n_steps`` >= 1. ``None`` leaves an option to Lightning's default."""
    limits = {"max_epochs": f", or -1 to train until {path}.max_steps", "max_steps": ", or -1 for no step limit",
              "accumulate_grad_batches": "", "log_every_n_steps": ""}
    for name, or_unlimited in limits.items():
        value = options.get(name)
        if value is None or (value == -1 and or_unlimited and not isinstance(value, bool)):
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{path}.{name}={value!r}: must be a whole number >= 1{or_unlimited}")
    if options.get("max_epochs") == -1 and options.get("max_steps") in (-1, None):
        raise ValueError(f"{path}.max_epochs=-1 sets no epoch limit, so training would never end: set "
                         f"{path}.max_steps >= 1 (training stops there; the learning-rate schedule spans it), "
                         "or max_epochs >= 1")
