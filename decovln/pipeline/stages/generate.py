"""``task=generate``: episodes of every split (VLN-CE json.gz + expert ``_gt.json.gz``) into the cache.

Builds the simulator and dataset through the registries, writes
``<cache>/episodes/<hash of simulator + dataset + expert config>/`` atomically (skipped when it
exists) and prints per split: episodes, mean path length, mean instruction length, vocabulary.
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from decovln.core.entries import is_complete
from decovln.core.episode_io import read_episodes
from decovln.core.progress import print_table
from decovln.pipeline.graph.episodes import (
    dataset_splits,
    episodes_dir,
    generate_episode_cache,
    split_statistics,
)
from decovln.pipeline.tasks import TASKS, RunContext


@TASKS.register("generate")
def generate(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    cached = is_complete(episodes_dir(cfg, ctx.cache_dir))
    directory = generate_episode_cache(cfg, ctx.cache_dir)
    stats = {split: split_statistics(read_episodes(directory / f"{split}.json.gz")) for split in dataset_splits(cfg)}
    rows = [(split, int(s["episodes"]), s["path_length_m"], s["instruction_words"], int(s["vocab_size"]))
            for split, s in stats.items()]
    title = f"Episodes ({cfg.dataset.name}){' [cached]' if cached else ''}: {directory}"
    print_table(title, ["split", "episodes", "mean path length (m)", "mean instruction (words)", "vocabulary"], rows)
    ctx.logger.log_metrics({f"episodes/{split}/{k}": v for split, s in stats.items() for k, v in s.items()})
    ctx.logger.log_table("episodes", ["split", "episodes", "path_length_m", "instruction_words", "vocab_size"], rows)
    return {"directory": str(directory), "cached": cached, "splits": stats}
