"""``task=collect``: expert demonstrations on the train split, stored per episode (memory-mapped)."""

from __future__ import annotations

from omegaconf import DictConfig

from decovln.core.demos import EpisodeStore
from decovln.core.graph import demos
from decovln.core.tasks import TASKS, RunContext


@TASKS.register("collect")
def collect(cfg: DictConfig, ctx: RunContext) -> dict[str, object]:
    path = demos.artifact(cfg, ctx)
    store = EpisodeStore(path)
    frames = sum(len(store.load(i).actions) + 1 for i in range(len(store)))
    print(f"demos: {len(store)} episodes, {frames} frames in {path}")
    return {"path": str(path), "episodes": len(store), "frames": frames}
