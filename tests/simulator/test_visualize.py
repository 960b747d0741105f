"""Top-down maps and episode videos from a real houses rollout."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pytest

from decovln.core import geometry
from decovln.pipeline.visualize import plot_topdown, save_video, topdown_video_frames


def walk(env) -> tuple[list[np.ndarray], np.ndarray]:
    """Six steps of one episode: its frames and its reference path."""
    obs, _ = env.reset(seed=1)
    frames = [obs["rgb"]]
    for a in (1, 1, 2, 1, 3, 1):
        obs, *_ = env.step(a)
        frames.append(obs["rgb"])
    return frames, np.array([geometry.position_to_xy(p) for p in env.episode.reference_path])


def test_topdown_png_and_gif(env, tmp_path):
    frames, ref = walk(env)
    png = plot_topdown(env.semantics(), tmp_path / "map.png", ref, env.trajectory, env.navigation_map(), "ep")
    image = imageio.imread(png)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200
    gif = save_video(frames, tmp_path / "ep.gif", fps=5)
    assert len(imageio.mimread(gif)) == len(frames)
    with pytest.raises(ValueError, match="must end in .gif or .mp4"):
        save_video(frames, tmp_path / "ep.avi")


def test_mp4_of_the_agent_view_beside_the_map(env, tmp_path):
    frames, ref = walk(env)
    traj = np.asarray(env.trajectory)
    pictures = list(topdown_video_frames(env.semantics(), frames, traj, ref, env.navigation_map(), "ep"))
    assert len(pictures) == len(frames) and len({p.shape for p in pictures}) == 1
    height, width = pictures[0].shape[:2]
    assert width > height >= frames[0].shape[0]
    scaled = height // frames[0].shape[0]
    top = (height - scaled * frames[0].shape[0]) // 2
    assert np.array_equal(pictures[3][top, :scaled * frames[0].shape[1]: scaled], frames[3][0])  # the view, scaled
    maps = [p[:, scaled * frames[0].shape[1]:] for p in pictures]
    assert (maps[0] != maps[-1]).any() and np.array_equal(maps[2], maps[3])  # it moves on the map; a turn does not
    mp4 = save_video(pictures, tmp_path / "ep.mp4", fps=5)
    reader = imageio.get_reader(mp4)
    assert reader.count_frames() == len(pictures)
    assert reader.get_data(0).shape[:2] == (height + height % 2, width + width % 2)
