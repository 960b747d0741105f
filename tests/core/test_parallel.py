"""Rollout workers: a part that fails to build raises its own error in the main process (no hang)."""

from __future__ import annotations

import pytest

from decovln.core.parallel import RolloutJob, run_rollouts
from decovln.core.types import Episode, Goal, Instruction


def broken_parts(**kwargs):
    raise ValueError("memory.k=0 must be >= 1")


def test_a_worker_that_cannot_build_its_parts_fails_the_run_with_its_message():
    episodes = [Episode(f"e{i}", 0, "s", [0, 0, 0], [0, 0, 0, 1], [Goal([1, 0, 1])], [[0, 0, 0]], Instruction("go"))
                for i in range(4)]
    with pytest.raises(ValueError, match=r"memory.k=0 must be >= 1"):
        run_rollouts(RolloutJob(broken_parts, {}), episodes, num_workers=2, batch_episodes=1)
    with pytest.raises(ValueError, match=r"memory.k=0 must be >= 1"):
        run_rollouts(RolloutJob(broken_parts, {}), episodes, num_workers=1)
