"""How many memory tokens voxel pruning removes: at its patch grid, and at the grid the ``vlm`` reads.

    python -m decovln.tools.voxel_pruning --runs runs [--episodes 100] [OVERRIDE ...]   # e.g. seed=1 dataset=rxr_style

The expert walks the world's ``eval.split`` episodes with ``memory=voxel``; at every decision the
memory's selection (K uniform frames, each frame's patch tokens pruned to the newest per voxel) is
read. The ``vlm`` keeps a memory frame pooled (``policy.pool``), and a pooled token counts as kept if
any of its patches is (``decovln.plugins.policies.vlm.vision.resize_mask``), so the share it loses
can be far smaller than the share pruned at the patch grid. The episodes come from the world's cache
(``<runs>/cache``), built there if missing.
"""

from __future__ import annotations

import argparse

import numpy as np

from decovln.core.interfaces import EXPERTS
from decovln.core.rollout import RolloutHook, SlotState, rollout
from decovln.pipeline.builders import build_policy, build_simulators, memory_factory
from decovln.pipeline.config import compose_config, register_configs
from decovln.pipeline.graph.episodes import load_episodes
from decovln.pipeline.report.render import markdown_table
from decovln.plugins.policies.vlm.vision import pooled_grid, resize_mask


def pruned_shares(masks: list[np.ndarray], pooled_side: int) -> tuple[float, float]:
    """Shares of tokens dropped by keep-masks ``[K, grid²]``: at the patch grid, and pooled to ``pooled_side``²."""
    rows = [row for mask in masks for row in mask]
    if not rows:
        return 0.0, 0.0
    patch = 1.0 - float(np.mean(np.concatenate(rows)))
    pooled = 1.0 - float(np.mean(np.concatenate([resize_mask(row, pooled_side).numpy() for row in rows])))
    return patch, pooled


class SelectionRecorder(RolloutHook):
    """Keeps every decision's memory token mask."""

    needs_memory = True

    def __init__(self) -> None:
        self.masks: list[np.ndarray] = []

    def on_decision(self, slot: int, state: SlotState, sim: object) -> bool:
        selection = state.memory.select()
        if selection.token_mask is not None and len(selection.indices):
            self.masks.append(selection.token_mask)
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", required=True, help="the world's runs folder (its cache/ holds the episodes)")
    parser.add_argument("--episodes", type=int, default=100, help="the first N episodes of eval.split")
    parser.add_argument("overrides", nargs="*", help="the world's overrides (seed=1 dataset=rxr_style ...)")
    args = parser.parse_args()
    register_configs()
    cfg = compose_config([*args.overrides, "memory=voxel", f"paths.runs={args.runs}"])
    vlm = cfg.policy
    if vlm.name != "vlm":
        raise SystemExit(f"policy={vlm.name}: the pooled grid is the vlm's; leave policy at vlm")
    pooled_side = pooled_grid(vlm.image_size // vlm.patch_size, vlm.pool)  # as the vlm pools a memory frame
    episodes = load_episodes(cfg, cfg.eval.split, cfg.paths.cache)[: args.episodes]
    recorder = SelectionRecorder()
    rollout(build_simulators(cfg.simulator, 1), episodes, build_policy({"name": "expert", "seed": cfg.seed}),
            memory_factory(cfg.memory), expert=EXPERTS.build(cfg.expert), hooks=[recorder])
    patch, pooled = pruned_shares(recorder.masks, pooled_side)
    grid = cfg.memory.patch_grid
    print(markdown_table(["episodes", "decisions", f"pruned at the patch grid ({grid}×{grid})",
                          f"dropped from the vlm's pooled tokens ({pooled_side}×{pooled_side})"],
                         [[str(len(episodes)), str(len(recorder.masks)), f"{100 * patch:.1f} %", f"{100 * pooled:.1f} %"]]))


if __name__ == "__main__":
    main()
