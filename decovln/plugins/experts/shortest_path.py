"""``shortest_path``: a ShortestPathFollower along the reference path (VLN-CE / StreamVLN style).

The follower is stateless, so it answers for any state, on or off the path (correction queries
states the policy reached):

1. **Goal.** Within ``goal_radius`` (geodesic) of the goal: STOP.
2. **Waypoint.** Waypoints are the reference path thinned to about ``waypoint_spacing`` metres
   (its corners kept). The agent is projected onto the nearest waypoint segment; the target is the
   first waypoint after that projection that is farther than ``waypoint_radius``, so the target
   advances waypoint by waypoint as the agent reaches them. A target that is unreachable falls
   back to the goal. With ``heading_weight`` > 0 a segment's distance counts ``heading_weight``
   metres more when it points against the agent's heading (``(1 - cos)/2`` of the angle between
   them): on a path that doubles back (the long-horizon split's stitched pairs) the position alone
   cannot tell the way out from the way back, the heading can, so the expert walks the path in
   order instead of stepping onto its later part where the two run side by side.
3. **Direction.** The geodesic field of the target (``Simulator.geodesic_distance``) is sampled one
   forward step away in every turn direction. MOVE_FORWARD while a step ahead makes at least
   ``cos(heading_tolerance)`` of a step's progress along the field; else turn towards the steepest
   descent. No direction makes progress: STOP. The tolerance keeps the expert from zig-zagging
   (forward, right, forward, left, ...) along paths whose direction is no multiple of the turn
   angle: its chunks become straight runs and clear turns, which a policy can learn from frames.
   ``heading_tolerance`` = half the turn angle is the strict follower.

Only the ``Simulator`` interface is used, so the expert works with any simulator plugin.
"""

from __future__ import annotations

import math

import numpy as np

from decovln.core import geometry
from decovln.core.actions import FORWARD_STEP_M, TURN_ANGLE_DEG, Action
from decovln.core.interfaces import EXPERTS, Expert, Simulator
from decovln.core.types import AgentState, Episode


@EXPERTS.register("shortest_path")
class ShortestPathExpert(Expert):
    def __init__(self, goal_radius: float = 0.5, waypoint_radius: float = 0.75, waypoint_spacing: float = 2.0,
                 forward_step: float = FORWARD_STEP_M, turn_angle: float = TURN_ANGLE_DEG,
                 heading_tolerance: float = 30.0, heading_weight: float = 0.0) -> None:
        if goal_radius <= 0 or waypoint_radius <= 0 or waypoint_spacing <= 0:
            raise ValueError("expert shortest_path: goal_radius, waypoint_radius and waypoint_spacing must be > 0, "
                             f"got {goal_radius}, {waypoint_radius}, {waypoint_spacing}")
        if not heading_weight >= 0:
            raise ValueError(f"expert shortest_path: heading_weight must be >= 0 m (0: the nearest segment), got {heading_weight}")
        self.heading_weight = float(heading_weight)
        self.goal_radius = float(goal_radius)
        self.waypoint_radius = float(waypoint_radius)
        self.waypoint_spacing = float(waypoint_spacing)
        self.forward_step = float(forward_step)
        self.turn = math.radians(turn_angle)
        if not 0 < heading_tolerance < 90:
            raise ValueError(f"expert shortest_path: heading_tolerance must be in (0, 90) degrees, got {heading_tolerance}")
        self.min_progress = self.forward_step * math.cos(math.radians(heading_tolerance))
        self._waypoints: dict[str, np.ndarray] = {}

    def waypoints(self, episode: Episode) -> np.ndarray:
        """The episode's reference path thinned to ``waypoint_spacing`` (corners and goal kept)."""
        key = f"{episode.scene_id}/{episode.episode_id}"
        if key not in self._waypoints:
            path = np.array([geometry.position_to_xy(p) for p in episode.reference_path]).reshape(-1, 2)
            goal = geometry.position_to_xy(episode.goal_position)
            if len(path) == 0 or np.linalg.norm(path[-1] - goal) > 1e-6:
                path = np.vstack([path, goal[None]]) if len(path) else np.array([goal])
            self._waypoints[key] = _thin(path, self.waypoint_spacing)
        return self._waypoints[key]

    def target(self, state: AgentState, episode: Episode) -> np.ndarray:
        wps = self.waypoints(episode)
        p = np.asarray(state.position, dtype=np.float64)[:2]
        if len(wps) == 1:
            return wps[0]
        a, b = wps[:-1], wps[1:]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
        cost = np.linalg.norm(a + t[:, None] * ab - p, axis=1)
        if self.heading_weight > 0:
            against = np.cos(np.arctan2(ab[:, 1], ab[:, 0]) - state.heading)
            cost = cost + self.heading_weight * (1.0 - against) / 2.0
        seg = int(np.argmin(cost))
        for k in range(seg + 1, len(wps)):
            if np.linalg.norm(wps[k] - p) > self.waypoint_radius or k == len(wps) - 1:
                return wps[k]
        return wps[-1]

    def next_action(self, simulator: Simulator, state: AgentState, episode: Episode) -> Action:
        p = np.asarray(state.position, dtype=np.float64)[:2]
        goal = geometry.position_to_xy(episode.goal_position)
        if simulator.geodesic_distance(p, goal) <= self.goal_radius:
            return Action.STOP
        target = self.target(state, episode)
        here = simulator.geodesic_distance(p, target)
        if not math.isfinite(here):
            target, here = goal, simulator.geodesic_distance(p, goal)
            if not math.isfinite(here):
                return Action.STOP
        best_angle, best = None, here
        n = max(4, int(round(2 * math.pi / self.turn)))
        for k in range(n):
            ang = state.heading + k * 2 * math.pi / n
            q = p + self.forward_step * np.array([math.cos(ang), math.sin(ang)])
            d = simulator.geodesic_distance(q, target)
            if k == 0 and here - d >= self.min_progress - 1e-6:
                return Action.MOVE_FORWARD
            if d < best - 1e-6:
                best, best_angle = d, ang
        if best_angle is None:
            return Action.STOP
        diff = geometry.wrap_angle(best_angle - state.heading)
        if abs(diff) <= self.turn / 2 + 1e-6:
            return Action.MOVE_FORWARD
        return Action.TURN_LEFT if diff > 0 else Action.TURN_RIGHT


def _thin(path: np.ndarray, spacing: float) -> np.ndarray:
    """Keep the start, every corner, the goal, and points about ``spacing`` apart in between."""
    keep = [0]
    run = 0.0
    for i in range(1, len(path) - 1):
        run += float(np.linalg.norm(path[i] - path[i - 1]))
        d1, d2 = path[i] - path[i - 1], path[i + 1] - path[i]
        n1, n2 = np.linalg.norm(d1), np.linalg.norm(d2)
        corner = n1 > 1e-9 and n2 > 1e-9 and float(d1 @ d2) / (n1 * n2) < math.cos(math.radians(10))
        if corner or run >= spacing:
            keep.append(i)
            run = 0.0
    keep.append(len(path) - 1)
    return path[sorted(set(keep))]
