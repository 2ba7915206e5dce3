"""Frames, fixed dimensions and the simulation clock of the kitchen world (no pybullet).

Pure functions on poses and quaternions shared by the scene, the base, the hands, the
primitives and the world functions; each keeps the exact floating-point expression the
world has always used (runs are compared byte for byte).
"""

from __future__ import annotations

import math

from roll_cli.core.geometry import Pose

G = 9.81
#: Hold positions of the hands in the base frame (base origin is 0.55 m above the floor).
HOLD = {"left": (0.12, 0.14, 0.5), "right": (0.12, -0.14, 0.5), "both": (0.14, 0.0, 0.5)}
#: Shoulders in the base frame.
SHOULDER = {"left": (0.2, 0.2, 0.35), "right": (0.2, -0.2, 0.35), "both": (0.2, 0.0, 0.35)}
BASE_Z = 0.55
CAMERA_Z = 1.35
LASER_Z = 0.3


class SimClock:
    """Simulated time: a tick counter times the control period.

    Args:
        dt: Seconds per control tick.
    """

    __slots__ = ("dt", "tick")

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.tick = 0

    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""
        return self.tick * self.dt


def yaw_of(q: tuple[float, float, float, float]) -> float:
    """Yaw (rotation about z) of quaternion ``q`` = (x, y, z, w)."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat(yaw: float) -> tuple[float, float, float, float]:
    """The quaternion of a rotation by ``yaw`` about z."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def to_base(p: Pose, x: float, y: float) -> tuple[float, float]:
    """World point (x, y) in the frame of pose ``p``."""
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    dx, dy = x - p.x, y - p.y
    return c * dx + s * dy, -s * dx + c * dy


def from_base(p: Pose, lx: float, ly: float) -> tuple[float, float]:
    """Point (lx, ly) of the frame of pose ``p`` in the world frame."""
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    return p.x + c * lx - s * ly, p.y + s * lx + c * ly


def trapezoid(d: float, vmax: float, amax: float) -> float:
    """Time to cover ``d`` from rest to rest with speed limit ``vmax`` and acceleration ``amax``."""
    if d <= 0:
        return 0.0
    if d >= vmax * vmax / amax:
        return d / vmax + vmax / amax
    return 2.0 * math.sqrt(d / amax)
