"""Conversions between VLN-CE (habitat, y up, agent faces -z) and the ground plane.

Ground plane: ``(x, y) = (X, -Z)``; heading is the angle CCW from +x. An identity rotation faces
-Z, which is +y, so ``heading = pi/2 + yaw`` where yaw is the rotation about the up axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def position_to_xy(position: Sequence[float]) -> np.ndarray:
    return np.array([position[0], -position[2]], dtype=np.float64)


def xy_to_position(xy: Sequence[float], height: float = 0.0) -> list[float]:
    return [float(xy[0]), float(height), float(-xy[1])]


def quaternion_to_heading(q: Sequence[float]) -> float:
    """Heading of a habitat rotation quaternion ``[x, y, z, w]`` (only its yaw is used)."""
    x, y, z, w = q
    yaw = math.atan2(2.0 * (w * y + x * z), 1.0 - 2.0 * (y * y + x * x))
    return wrap_angle(math.pi / 2 + yaw)


def heading_to_quaternion(heading: float) -> list[float]:
    yaw = heading - math.pi / 2
    return [0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)]


def wrap_angle(theta: float) -> float:
    """Wrap to (-pi, pi]."""
    return math.pi - (math.pi - theta) % (2 * math.pi)
