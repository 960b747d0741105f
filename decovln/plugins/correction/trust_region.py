"""``trust_region``: the paper's Algorithm 1 (correction data collection).

At every step ``DM(s_t) = min_{s* in P_exp} d_g(s_t, s*)``; a state with
``on_path_tolerance < DM <= tau`` is stored with the expert's label, ``DM > tau`` aborts the
episode, and the episode also ends at the goal (STOP) or on failure (step limit).

The paper's ``0 < DM`` cannot be tested on continuous positions: an agent exactly on the reference
polyline reads a few centimetres (the geodesic field lives on a grid and is interpolated). The
default tolerance, 0.1 m, is two cells of the houses grid (0.05 m) and under half a forward step
(0.125 m): states the expert's own rollout also visits are not stored, while one sideways step off
the path already counts as a deviation.
"""

from __future__ import annotations

from decovln.core.interfaces import CORRECTIONS, CorrectionStrategy, StepLabel


@CORRECTIONS.register("trust_region")
class TrustRegion(CorrectionStrategy):
    iterations = 1

    def __init__(self, tau: float = 3.0, on_path_tolerance: float = 0.1) -> None:
        if not 0 <= on_path_tolerance < tau:
            raise ValueError(f"correction 'trust_region': need 0 <= on_path_tolerance < tau, "
                             f"got on_path_tolerance={on_path_tolerance}, tau={tau}")
        self.tau, self.on_path_tolerance = float(tau), float(on_path_tolerance)

    @property
    def region(self) -> tuple[float, float]:
        return self.on_path_tolerance, self.tau

    def label(self, distance_to_path: float) -> StepLabel:
        if distance_to_path > self.tau:
            return StepLabel.ABORT
        return StepLabel.STORE if distance_to_path > self.on_path_tolerance else StepLabel.SKIP
