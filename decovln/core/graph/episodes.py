"""Episodes: the dataset's splits, each with the dense expert locations (``task=generate``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from decovln.core.episodes import episodes_key, generate_episode_cache, load_episodes, load_ground_truth
from decovln.core.tasks import RunContext
from decovln.core.types import Episode


def key(cfg: DictConfig) -> dict[str, Any]:
    return episodes_key(cfg)


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    return generate_episode_cache(cfg, ctx.cache_dir)


def for_split(cfg: DictConfig, ctx: RunContext, split: str) -> list[Episode]:
    """The cached episodes of a split, each with its dense expert locations in ``info["gt_locations"]``
    (the nDTW reference, as VLN-CE uses the ``_gt.json.gz`` locations)."""
    episodes = load_episodes(cfg, split, ctx.cache_dir)
    ground_truth = load_ground_truth(cfg, split, ctx.cache_dir)
    for e in episodes:
        if e.episode_id in ground_truth:
            e.info["gt_locations"] = ground_truth[e.episode_id]["locations"]
    return episodes


def step_limit(cfg: DictConfig, split: list[Episode]) -> int | None:
    """``eval.step_limit_factor`` times the longest expert trajectory of the split (its dense
    ``gt_locations``, one per step), so failing episodes end early; ``None``: the simulator's limit."""
    factor = cfg.eval.get("step_limit_factor")
    if factor is None:
        return None
    lengths = [len(e.info.get("gt_locations") or ()) for e in split]
    if not lengths or max(lengths) == 0:
        raise ValueError(f"eval.step_limit_factor={factor}: the split's episodes have no expert trajectories "
                         "(gt_locations); set eval.step_limit_factor=null")
    return int(math.ceil(float(factor) * max(lengths)))


def across_scenes(split: list[Episode], count: int) -> list[Episode]:
    """The first ``count`` episodes of ``split`` taken round robin over its scenes (each scene's
    episodes in split order), so that a subset covers every house instead of the first few."""
    if count < 0:
        raise ValueError(f"eval.num_episodes={count}: must be >= 0 (null: the whole split)")
    by_scene: dict[str, list[Episode]] = {}
    for e in split:
        by_scene.setdefault(e.scene_id, []).append(e)
    rounds = max((len(v) for v in by_scene.values()), default=0)
    order = [episodes[i] for i in range(rounds) for episodes in by_scene.values() if i < len(episodes)]
    return order[:count]
