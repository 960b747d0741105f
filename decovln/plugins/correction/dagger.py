"""``dagger``: VLN-CE's DAgger trainer over the one loop.

Round ``i = 1..iterations`` (round 0 is the SFT on expert demos, i.e. ``β = 1``) rolls out the
current policy with ``β_i = p^i`` mixing **per step**: at each step, with probability ``β_i`` the
expert's action is executed instead of the policy's (the policy's remaining chunk is dropped and it
decides again from the reached state). Every visited state is labelled with the expert's action;
no episode is aborted. Rounds are aggregated and the policy is retrained between rounds. ``p = 0``
(``β = 0``) is StreamVLN's setting: pure policy rollouts.

The coin of step ``t`` is drawn from ``(seed, round, episode_id, t)``, so the mixing does not depend
on how episodes are spread over workers.
"""

from __future__ import annotations

import zlib

import numpy as np

from decovln.core.interfaces import CORRECTIONS, CorrectionStrategy, StepLabel


@CORRECTIONS.register("dagger")
class DAgger(CorrectionStrategy):
    def __init__(self, p: float = 0.75, iterations: int = 3, seed: int = 0) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"correction 'dagger': p={p} must be in [0, 1]")
        if iterations < 1:
            raise ValueError(f"correction 'dagger': iterations={iterations} must be >= 1")
        self.p, self.iterations, self.seed = float(p), int(iterations), int(seed)

    def beta(self, iteration: int) -> float:
        return self.p ** iteration

    def label(self, distance_to_path: float) -> StepLabel:
        return StepLabel.STORE

    def expert_acts(self, iteration: int, episode_id: str, t: int) -> bool:
        beta = self.beta(iteration)
        if beta <= 0.0:
            return False
        rng = np.random.default_rng([self.seed, iteration, zlib.crc32(episode_id.encode()), t])
        return bool(rng.random() < beta)
