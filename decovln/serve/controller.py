"""Action chunk → relative pose → smooth motion of a unicycle base.

The paper's onboard controller does not execute a chunk's actions one by one: it composes them into
one relative pose (``decovln.core.actions.chunk_to_pose``: ``[forward 25 cm, forward 25 cm, turn
left 15°, stop]`` → ``(0.5 m, 0, +15°)``), makes it a target in the world frame and drives there
smoothly. ``UnicycleController`` is a polar-coordinate pose tracker (Astolfi's law:
``v = k_rho·ρ``, ``ω = k_alpha·α + k_beta·β``) with velocity limits, braking distance limits and
acceleration (rate) limits on both commands, so every command sequence it emits is feasible for a
base with those limits. ``plan`` gives the targets of a chunk: one holistic pose (``pose`` mode)
or one per action, each from the pose reached by the one before (``actions`` mode, the discrete
stop-and-go execution the paper replaces).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from decovln.core.actions import Action, chunk_to_pose
from decovln.core.geometry import wrap_angle

EXECUTIONS = ("pose", "actions")
Pose = tuple[float, float, float]  # x, y, heading (radians, CCW from +x)


@dataclass(frozen=True)
class Limits:
    """The base's limits and the controller's tolerances (``robot.controller`` config node)."""

    max_linear: float = 0.5          # m/s
    max_angular: float = 1.2         # rad/s
    max_linear_accel: float = 1.0    # m/s²
    max_angular_accel: float = 4.0   # rad/s²
    position_tolerance: float = 0.03  # m
    heading_tolerance: float = 0.03   # rad
    k_rho: float = 4.0
    k_alpha: float = 8.0
    k_beta: float = -2.0
    stall_s: float = 1.0             # no progress for this long: the target counts as reached (blocked)

    def __post_init__(self) -> None:
        for name in ("max_linear", "max_angular", "max_linear_accel", "max_angular_accel", "position_tolerance",
                     "heading_tolerance", "k_rho", "stall_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"robot.controller.{name}={getattr(self, name)} must be > 0")
        if not (self.k_beta < 0 < self.k_rho < self.k_alpha):
            raise ValueError(f"robot.controller gains k_rho={self.k_rho}, k_alpha={self.k_alpha}, "
                             f"k_beta={self.k_beta}: the pose law converges for k_beta < 0 < k_rho < k_alpha")


def compose(pose: Pose, delta: Sequence[float]) -> Pose:
    """``pose ⊕ delta``: a relative pose (forward, left, dθ) in ``pose``'s frame, in the world frame."""
    x, y, h = pose
    dx, dy, dh = delta
    c, s = math.cos(h), math.sin(h)
    return x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(h + dh)


def relative(pose: Pose, target: Pose) -> Pose:
    """``target`` in ``pose``'s frame (the inverse of ``compose``)."""
    x, y, h = pose
    c, s = math.cos(h), math.sin(h)
    ex, ey = target[0] - x, target[1] - y
    return c * ex + s * ey, -s * ex + c * ey, wrap_angle(target[2] - h)


def plan(actions: Sequence[int], execution: str, forward_step: float, turn_angle_deg: float) -> list[Pose]:
    """The relative poses a chunk is executed as: one (``pose``) or one per action up to a STOP
    (``actions``); empty when the chunk starts with STOP."""
    if execution not in EXECUTIONS:
        raise ValueError(f"robot.execution={execution!r}; valid: {', '.join(EXECUTIONS)}")
    moves = moves_before_stop(actions)
    if not moves:
        return []
    if execution == "pose":
        return [chunk_to_pose(moves, forward_step, turn_angle_deg)]
    return [chunk_to_pose([a], forward_step, turn_angle_deg) for a in moves]


def moves_before_stop(actions: Sequence[int]) -> list[int]:
    """The actions a chunk executes: those before its first STOP."""
    moves = [int(a) for a in actions]
    return moves[: moves.index(Action.STOP)] if Action.STOP in moves else moves


def integrate(pose: Pose, v: float, w: float, dt: float) -> Pose:
    """An ideal unicycle over ``dt`` (midpoint heading), for tests and previews."""
    mid = pose[2] + 0.5 * w * dt
    return pose[0] + v * dt * math.cos(mid), pose[1] + v * dt * math.sin(mid), wrap_angle(pose[2] + w * dt)


class UnicycleController:
    """Tracks one world-frame pose target at a time; ``update`` returns the next ``(v, ω)``."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.v = self.w = 0.0
        self.target: Pose | None = None
        self.stalled = 0
        self._initial_cost = 0.0
        self._best_cost = math.inf
        self._since_progress = 0.0
        self._aligning = False
        self._passed = False

    # ------------------------------------------------------------------ targets
    def set_target(self, target: Pose, pose: Pose) -> None:
        self.target = target
        self._initial_cost = max(self._cost(pose), 1e-9)
        self._best_cost, self._since_progress, self._aligning, self._passed = math.inf, 0.0, False, False

    def clear(self) -> None:
        """Drop the target; the base brakes at its acceleration limits."""
        self.target = None

    @property
    def overshoot(self) -> float:
        """How far behind the base a target may lie and still count as reached in position: the braking
        distance from full speed, plus the position tolerance."""
        lim = self.limits
        return lim.max_linear ** 2 / (2.0 * lim.max_linear_accel) + lim.position_tolerance

    @property
    def moving(self) -> bool:
        return abs(self.v) > 1e-6 or abs(self.w) > 1e-6

    def remaining(self, pose: Pose) -> float:
        """Share of the current target's estimated time to go still left (0 without a target)."""
        return 0.0 if self.target is None else min(1.0, self._cost(pose) / self._initial_cost)

    def time_to_go(self, pose: Pose) -> float:
        """Estimated seconds to the current target at full speed (0 without a target)."""
        return 0.0 if self.target is None else self._cost(pose)

    @property
    def since_progress(self) -> float:
        """Seconds the base has come no closer to the current target (0 without a target)."""
        return 0.0 if self.target is None else self._since_progress

    def _cost(self, pose: Pose) -> float:
        """Estimated seconds to the target at full speed: distance plus heading error."""
        ex, ey, eh = relative(pose, self.target)
        return math.hypot(ex, ey) / self.limits.max_linear + abs(eh) / self.limits.max_angular

    # ------------------------------------------------------------------ control
    def update(self, pose: Pose, dt: float) -> tuple[float, float]:
        """The command for the next ``dt`` seconds; clears the target once reached (or stalled)."""
        v_des, w_des = (0.0, 0.0) if self.target is None else self._law(pose, dt)
        lim = self.limits
        self.v = _step_towards(self.v, v_des, lim.max_linear_accel * dt)
        self.w = _step_towards(self.w, w_des, lim.max_angular_accel * dt)
        return self.v, self.w

    def _law(self, pose: Pose, dt: float) -> tuple[float, float]:
        lim = self.limits
        ex, ey, eh = relative(pose, self.target)
        rho = math.hypot(ex, ey)
        cost = self._cost(pose)
        if cost < self._best_cost - 1e-3 * self._initial_cost:
            self._best_cost, self._since_progress = cost, 0.0
        else:
            self._since_progress += dt
        alpha = math.atan2(ey, ex)
        # a target the base has driven past by no more than it needs to brake (a chunk composed on an
        # older frame's pose while the base was still rolling): its position counts as reached, and stays
        # so while the base brakes on past it, since the base does not reverse and turning round to drive
        # back a few centimetres is no correction
        behind = abs(alpha) > math.pi / 2
        self._passed = behind and (self._passed or rho <= self.overshoot)
        in_place = rho <= lim.position_tolerance or self._passed
        if in_place and abs(eh) <= lim.heading_tolerance or self._since_progress > lim.stall_s:
            self.stalled += int(self._since_progress > lim.stall_s)
            self.target = None
            return 0.0, 0.0
        # hysteresis: once within the position tolerance, only the heading is corrected (unless pushed far off)
        self._aligning = in_place or (self._aligning and rho <= 3 * lim.position_tolerance)
        if self._aligning:
            return 0.0, _braked(lim.k_alpha * eh, eh, lim.max_angular, lim.max_angular_accel, lim.heading_tolerance)
        beta = wrap_angle(eh - alpha)
        if abs(alpha) > math.pi / 2:  # behind: turn in place towards it (the base does not reverse)
            return 0.0, _braked(lim.k_alpha * alpha, alpha, lim.max_angular, lim.max_angular_accel, 0.0)
        v = _braked(lim.k_rho * rho, rho, lim.max_linear, lim.max_linear_accel, lim.position_tolerance) * math.cos(alpha)
        w = lim.k_alpha * alpha + lim.k_beta * beta
        return v, max(-lim.max_angular, min(lim.max_angular, w))


def _braked(command: float, error: float, limit: float, accel: float, tolerance: float) -> float:
    """``command`` within ``±limit`` and no faster than the base can brake to rest at the target
    (``sqrt(2·accel·distance)``, the distance measured to half the tolerance)."""
    room = max(abs(error) - 0.5 * tolerance, 0.0)
    magnitude = min(abs(command), limit, math.sqrt(2.0 * accel * room))
    return math.copysign(magnitude, command)


def _step_towards(value: float, goal: float, max_change: float) -> float:
    return value + max(-max_change, min(max_change, goal - value))
