"""Start-up checks: every plugin node and stage option is validated before any stage does work.

A bad value (``memory.k=abc``, ``eval.shard=3/2``, ``dataset.invalid=maybe``) then fails in a second,
naming the option and the plugin it belongs to, instead of after minutes of episode generation and
encoder pretraining. Cheap plugins (memory, expert, correction) are built once, so their own checks
run; the others (simulator, dataset, encoder, policy) have their option names and simple types
checked against their constructor (``Registry.check``), since building them costs time or downloads.
"""

from __future__ import annotations

from omegaconf import DictConfig

from decovln.core.builders import memory_factory
from decovln.core.config import resolved_dict
from decovln.core.episodes import dataset_options, dataset_splits, invalid_policy
from decovln.core.input_ablation import check_ablation
from decovln.core.visualize import video_format
from decovln.core.interfaces import CORRECTIONS, DATASETS, ENCODERS, EXPERTS, POLICIES, SIMULATORS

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
    if "eval" in cfg:
        from decovln.core.graph.eval import parse_shard

        parse_shard(cfg.eval.shard)
        video_format(cfg.eval.get("video"))
        check_ablation(cfg.eval.get("ablate"))
