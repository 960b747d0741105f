"""The memory strip: which frames two memory strategies keep on one episode, with relevance and time.

An expert-like walk is rendered through the simulator interface only: on a val_unseen episode the
agent follows ``shortest_path`` from start to goal, turning in ``turn_angle`` steps and moving in
``forward_step`` steps, one frame per action, as VLN-CE's discrete actions would.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from decovln.core.geometry import position_to_xy, quaternion_to_heading, wrap_angle
from decovln.core.interfaces import MemoryStrategy, Simulator
from decovln.core.types import AgentState, Episode, FrameRecord, MemorySelection


def expert_walk(simulator: Simulator, episode: Episode, max_frames: int) -> list[dict[str, np.ndarray]]:
    """Frames (rgb, depth, pose) of a turn-then-move walk along the shortest path to the goal, in the
    simulator's own step sizes."""
    forward_step = simulator.forward_step
    simulator.load_scene(episode.scene_id)
    xy = position_to_xy(episode.start_position)
    heading = quaternion_to_heading(episode.start_rotation)
    waypoints = simulator.shortest_path(xy, position_to_xy(episode.goal_position))
    if len(waypoints) == 0:
        raise ValueError(f"episode {episode.episode_id}: goal unreachable in scene {episode.scene_id}")
    turn = math.radians(simulator.turn_angle)
    frames = []

    def shoot() -> None:
        frame = simulator.render_frame(AgentState(xy.copy(), heading))
        frames.append({"rgb": frame["rgb"], "depth": frame["depth"], "pose": (float(xy[0]), float(xy[1]), heading)})

    shoot()
    for target in waypoints[1:]:
        while len(frames) < max_frames:
            delta = np.asarray(target, dtype=np.float64) - xy
            if np.linalg.norm(delta) < forward_step / 2:
                break
            error = wrap_angle(math.atan2(delta[1], delta[0]) - heading)
            if abs(error) > turn / 2:
                heading = wrap_angle(heading + math.copysign(turn, error))
            else:
                xy = xy + forward_step * np.array([math.cos(heading), math.sin(heading)])
            shoot()
    return frames


def run_strategy(memory: MemoryStrategy, frames: list[dict], embeddings: torch.Tensor,
                 instruction: torch.Tensor) -> MemorySelection:
    memory.reset(instruction)
    for t, (frame, emb) in enumerate(zip(frames, embeddings)):
        memory.observe(FrameRecord(t, frame["rgb"], frame["depth"], frame["pose"], emb.numpy()))
    return memory.select()


def strip_figure(path: Path, instruction_text: str, frames: list[dict], relevance: np.ndarray,
                 selections: dict[str, MemorySelection]) -> None:
    """One row of chosen frames per strategy (time and relevance under each), then relevance over time;
    a token mask (square patch grid per frame) dims the pruned patches."""
    k = max(len(s.indices) for s in selections.values())
    rows = len(selections)
    fig = plt.figure(figsize=(1.6 * max(k, 4), 1.9 * rows + 2.2))
    grid = fig.add_gridspec(rows + 1, max(k, 1), height_ratios=[1.0] * rows + [1.1])
    for r, (name, sel) in enumerate(selections.items()):
        for c in range(k):
            ax = fig.add_subplot(grid[r, c])
            ax.set_xticks([]), ax.set_yticks([])
            if c >= len(sel.indices):
                ax.axis("off")
                continue
            t = sel.indices[c]
            image = frames[t]["rgb"].astype(np.float32) / 255.0
            if sel.token_mask is not None:  # dim the pruned patch tokens
                h, w = image.shape[:2]
                patch_grid = math.isqrt(sel.token_mask[c].size)
                keep = sel.token_mask[c].reshape(patch_grid, patch_grid)
                image = image * np.kron(np.where(keep, 1.0, 0.25), np.ones((math.ceil(h / patch_grid), math.ceil(w / patch_grid))))[:h, :w, None]
            ax.imshow(image)
            ax.set_title(f"t={t}  rel={relevance[t]:.2f}", fontsize=7)
            if c == 0:
                ax.set_ylabel(name, fontsize=9)
    ax = fig.add_subplot(grid[rows, :])
    ax.plot(relevance, color="0.5", lw=1, label="cos(frame, instruction)")
    for i, (name, sel) in enumerate(selections.items()):
        ax.scatter(sel.indices, relevance[sel.indices], s=28, marker="ov^s"[i % 4], zorder=3, label=name)
    ax.set_xlabel("t (frame)"), ax.set_ylabel("relevance")
    ax.legend(fontsize=7, loc="best")
    title = instruction_text if len(instruction_text) < 110 else instruction_text[:107] + "..."
    fig.suptitle(f"Memory at the last step (t={len(frames) - 1}): \"{title}\"", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def selection_stats(sel: MemorySelection, embeddings: torch.Tensor, relevance: np.ndarray, eligible: int) -> list[float]:
    """Mean relevance, largest time gap not covered, mean pairwise cosine (redundancy)."""
    if not sel.indices:
        return [float("nan")] * 3
    idx = sel.indices
    emb = embeddings[idx]
    pair = (emb @ emb.T)[~torch.eye(len(idx), dtype=torch.bool)]
    gaps = np.diff([-1, *idx, eligible])
    return [float(relevance[idx].mean()), float(gaps.max()), float(pair.mean()) if len(idx) > 1 else float("nan")]
