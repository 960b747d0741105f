"""``task=memory_demo``: the memory strip of one val_unseen episode (``memory=`` vs ``task.baseline``,
composed from its ``conf/memory/<baseline>.yaml`` with ``memory.k``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from omegaconf import DictConfig

from decovln.core.interfaces import DATASETS, MEMORY, SIMULATORS
from decovln.core.progress import print_table
from decovln.pipeline.config import compose_option, resolved_dict
from decovln.pipeline.graph.encoder import load_encoder
from decovln.pipeline.graph.episodes import dataset_options
from decovln.pipeline.memory_strip import expert_walk, run_strategy, selection_stats, strip_figure
from decovln.pipeline.tasks import TASKS, RunContext


@TASKS.register("memory_demo")
def memory_demo(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    opts = cfg.task
    encoder = load_encoder(cfg, ctx.cache_dir, ctx.logger)
    simulator = SIMULATORS.build(cfg.simulator)
    episodes = DATASETS.build(dataset_options(cfg)).episodes(opts.split, simulator)
    if not 0 <= opts.episode_index < len(episodes):
        raise ValueError(f"task.episode_index={opts.episode_index}: split {opts.split} has {len(episodes)} episodes")
    # the longest of the first few episodes shows the memory best
    episode = max(episodes[opts.episode_index : opts.episode_index + opts.candidates],
                  key=lambda e: float(e.info.get("geodesic_distance", 0.0)))
    frames = expert_walk(simulator, episode, int(opts.max_frames))
    simulator.close()
    embeddings = encoder.encode_images(np.stack([f["rgb"] for f in frames]))
    instruction = encoder.encode_texts([episode.instruction.instruction_text])[0]
    relevance = (embeddings @ instruction).numpy()
    baseline = {**resolved_dict(compose_option(cfg, "memory", opts.baseline)), "k": cfg.memory.k}
    strategies = {opts.baseline: MEMORY.build(baseline), cfg.memory.name: MEMORY.build(cfg.memory)}
    selections = {name: run_strategy(memory, frames, embeddings, instruction) for name, memory in strategies.items()}
    path = ctx.run_dir / "memory_strip.png"
    ctx.run_dir.mkdir(parents=True, exist_ok=True)
    strip_figure(path, episode.instruction.instruction_text, frames, relevance, selections)
    eligible = max(0, len(frames) - strategies[cfg.memory.name].recent_window)
    rows = [[name, *selection_stats(sel, embeddings, relevance, eligible)] for name, sel in selections.items()]
    columns = ["strategy", "mean relevance", "largest gap (frames)", "mean pairwise cos"]
    print_table(f"memory at t={len(frames) - 1}, episode {episode.episode_id} ({len(frames)} frames)", columns, rows)
    ctx.logger.log_table("memory_demo", columns, rows)
    ctx.logger.log_image("memory_strip", path)
    print(f"wrote {path}")
    return {"figure": str(path), "episode_id": episode.episode_id, "frames": len(frames),
            "selections": {name: sel.indices for name, sel in selections.items()}}
