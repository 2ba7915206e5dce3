"""Poses and the small geometry that plans, automata and features share."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Pose:
    """A pose on the kitchen floor plane plus height: position in metres, yaw in radians."""

    x: float
    y: float
    z: float = 0.0
    yaw: float = 0.0

    def to_json(self) -> dict[str, float]:
        """Plain-data form stored in the experience store."""
        return {"x": self.x, "y": self.y, "z": self.z, "yaw": self.yaw}

    @staticmethod
    def from_json(d: dict[str, float]) -> Pose:
        """Inverse of :meth:`to_json`."""
        return Pose(float(d["x"]), float(d["y"]), float(d.get("z", 0.0)), float(d.get("yaw", 0.0)))


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def distance(a: Pose, b: Pose) -> float:
    """Planar Euclidean distance between two poses."""
    return math.hypot(b.x - a.x, b.y - a.y)


def bearing(a: Pose, b: Pose) -> float:
    """Direction from ``a`` to ``b`` in the world frame."""
    return math.atan2(b.y - a.y, b.x - a.x)
