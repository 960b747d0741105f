"""The renderer's images at fixed poses equal the stored frames of the previous renderer (before the
throughput work): RGB and segmentation pixel for pixel, depth within 1 mm. A change that is meant to
alter the images regenerates ``data/render_golden.npz`` and says so in its commit."""

from pathlib import Path

import numpy as np
import pytest

from decovln.core.types import AgentState
from decovln.plugins.simulators.houses.env import HousesEnv

GOLDEN = Path(__file__).parent / "data" / "render_golden.npz"


@pytest.fixture(scope="module")
def golden():
    return np.load(GOLDEN)


@pytest.fixture(scope="module")
def frames(golden):
    env = HousesEnv(resolution=64, num_train_scenes=2, num_val_unseen_scenes=1, seed=0)
    out = []
    for scene, (x, y, h) in zip(golden["scenes"], golden["poses"]):
        env.load_scene(str(scene))
        out.append(env.render_frame(AgentState(np.array([x, y]), float(h))))
    env.close()
    return out


def test_rgb_and_segmentation_are_pixel_identical(golden, frames):
    for k, f in enumerate(frames):
        assert np.array_equal(f["rgb"], golden["rgb"][k]), f"frame {k} ({golden['scenes'][k]}): RGB differs"
        assert np.array_equal(f["segmentation"], golden["segmentation"][k]), f"frame {k}: segmentation differs"


def test_depth_within_a_millimetre(golden, frames):
    for k, f in enumerate(frames):
        err = np.abs(f["depth"][..., 0] - golden["depth"][k]).max()
        assert err < 1e-3, f"frame {k} ({golden['scenes'][k]}): depth differs by {err:.4f} m"
