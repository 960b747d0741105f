"""Top-down maps and episode videos from a real houses rollout."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pytest

from decovln.core import geometry
from decovln.core.visualize import plot_topdown, save_video


def test_topdown_png_and_gif(env, tmp_path):
    obs, _ = env.reset(seed=1)
    frames = [obs["rgb"]]
    for a in (1, 1, 2, 1, 3, 1):
        obs, *_ = env.step(a)
        frames.append(obs["rgb"])
    ref = np.array([geometry.position_to_xy(p) for p in env.episode.reference_path])
    png = plot_topdown(env.semantics(), tmp_path / "map.png", ref, env.trajectory, env.navigation_map(), "ep")
    image = imageio.imread(png)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200
    gif = save_video(frames, tmp_path / "ep.gif", fps=5)
    assert len(imageio.mimread(gif)) == len(frames)
    with pytest.raises(ValueError, match="must end in .gif or .mp4"):
        save_video(frames, tmp_path / "ep.avi")
