"""``task=collect``: expert demonstrations on the train split, stored per episode (memory-mapped).

Prints the demos' size on disk per step and, when it collected them now, the episodes per second."""

from __future__ import annotations

import time

from omegaconf import DictConfig

from decovln.core.entries import is_complete
from decovln.pipeline.graph import demos
from decovln.pipeline.graph.demos import EpisodeStore
from decovln.pipeline.tasks import TASKS, RunContext


@TASKS.register("collect")
def collect(cfg: DictConfig, ctx: RunContext) -> dict[str, object]:
    fresh = not is_complete(demos.path(cfg, ctx))
    start = time.perf_counter()
    path = demos.artifact(cfg, ctx)
    seconds = time.perf_counter() - start
    store = EpisodeStore(path)
    frames = sum(len(store.load(i).actions) + 1 for i in range(len(store)))
    size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    print(f"demos: {len(store)} episodes, {frames} frames, {size / 2**20:.1f} MiB "
          f"({size / max(1, frames):,.0f} bytes per step) in {path}")
    out: dict[str, object] = {"path": str(path), "episodes": len(store), "frames": frames, "bytes_per_step": size / max(1, frames)}
    if fresh:
        out["episodes_per_second"] = len(store) / seconds
        print(f"collected in {seconds:.1f} s: {out['episodes_per_second']:.2f} episodes/s")
    ctx.logger.log_metrics({f"collect/{k}": float(v) for k, v in out.items() if k != "path"})
    return out
