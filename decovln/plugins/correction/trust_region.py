"""``trust_region``: the paper's Algorithm 1 (correction data collection).

At every step ``DM(s_t) = min_{s* in P_exp} d_g(s_t, s*)``; a state with
``on_path_tolerance < DM <= tau`` is stored with the expert's label, ``DM > tau`` aborts the
episode, and the episode also ends at the goal (STOP) or on failure (step limit).

The default, ``on_path_tolerance = 0``, is the paper's ``0 < DM``. On continuous positions it holds
for almost every visited state: even an agent exactly on the reference polyline reads a few
centimetres (the geodesic field lives on a 0.05 m grid and is interpolated), so every state inside
the region is stored, the on-path ones with their forward and STOP labels included. A tolerance
> 0 keeps only the states that left the path; at 0.1 m (two grid cells) the small-scale VLM's
correction set held no STOP label and 18 % forward labels, and its fine-tuned policy stopped in no
episode (README, "Corrective fine-tuning").

``DM`` is measured to the episode's reference polyline (waypoints every 2 m), not, as the paper
writes, to the nearest of the expert's states. Replayed on the seed-1 main job's collection (1,003
recorded steps, tau = 3 m; ``python -m decovln.tools.dm_reference --runs <the job's runs>``), the two
differ by 1.7 cm at the median and 0.49 m at most, and change 0.30 % of the labels (two skips
become stores, one store a skip; no abort moves), so only the polyline is offered.
"""

from __future__ import annotations

from decovln.core.interfaces import CORRECTIONS, CorrectionStrategy, StepLabel


@CORRECTIONS.register("trust_region")
class TrustRegion(CorrectionStrategy):
    iterations = 1

    def __init__(self, tau: float = 3.0, on_path_tolerance: float = 0.0) -> None:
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
