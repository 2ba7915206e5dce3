"""The robot's mobile base: its pose and speed as pybullet reports them, the velocity
command and its actuation noise, braking, the acceleration and speed limits, and the
laser that measures the free distance ahead."""

from __future__ import annotations

import math
import random
from typing import TYPE_CHECKING

from roll_cli.core.geometry import Pose
from roll_cli.world.kitchen._pybullet import import_pybullet
from roll_cli.world.kitchen.floor import Floor
from roll_cli.world.kitchen.frames import LASER_Z, G, yaw_of
from roll_cli.world.kitchen.hands import Hands
from roll_cli.world.kitchen.layout import Layout
from roll_cli.world.kitchen.scene import Scene

if TYPE_CHECKING:
    from roll_cli.world.kitchen.actions import KitchenAction

pb = import_pybullet()


class RobotBase:
    """The differential-drive base.

    Args:
        layout: The world layout (robot parameters, noise).
        scene: The scene (robot body, its radius and mass).
        floor: The floor (friction and wetness under the robot).
        hands: The hands (the load they carry).
        dt: Seconds per control tick.

    Attributes:
        pose: The base's pose after the last tick (z is 0).
        v: Commanded forward speed (m/s).
        w: Commanded turn rate (rad/s).
        v_meas: Measured speed over the floor (m/s).
        navigation: The navigation action driving the base, or None (then it brakes).
        rng: The seeded actuation-noise stream (a release's placing error draws from it
            too, in the order the actions run).
    """

    def __init__(self, layout: Layout, scene: Scene, floor: Floor, hands: Hands, dt: float) -> None:
        self.layout = layout
        self.spec = layout.robot
        self.scene = scene
        self.floor = floor
        self.hands = hands
        self.dt = dt
        s = self.spec.start
        self.pose = Pose(s.x, s.y, 0.0, s.yaw)
        self.v = 0.0
        self.w = 0.0
        self.v_meas = 0.0
        self.navigation: KitchenAction | None = None
        self.rng = random.Random(0)

    def reset(self, rng: random.Random) -> None:
        """Stand still at the start pose; ``rng`` draws the actuation noise."""
        self.rng = rng
        self.navigation = None
        self.v = 0.0
        self.w = 0.0
        self.v_meas = 0.0
        s = self.spec.start
        self.pose = Pose(s.x, s.y, 0.0, s.yaw)

    def read_state(self) -> None:
        """Read the pose and speed from the simulation."""
        cid = self.scene.cid
        pos, orn = pb.getBasePositionAndOrientation(self.scene.robot, physicsClientId=cid)
        lin, _ = pb.getBaseVelocity(self.scene.robot, physicsClientId=cid)
        self.pose = Pose(pos[0], pos[1], 0.0, yaw_of(orn))
        self.v_meas = math.hypot(lin[0], lin[1])

    def command(self, v: float, w: float) -> None:
        """Set the velocity command (applied on the next tick)."""
        self.v, self.w = v, w

    def hold_still(self) -> None:
        """Zero the command and the body's velocity at once."""
        self.v = self.w = 0.0
        pb.resetBaseVelocity(self.scene.robot, (0, 0, 0), (0, 0, 0), physicsClientId=self.scene.cid)

    def brake(self) -> None:
        """Slow the command down at the acceleration limits (when nothing drives)."""
        a_lim, alpha_lim, _ = self.limits()
        dv, dw = a_lim * self.dt, alpha_lim * self.dt
        self.v = math.copysign(max(abs(self.v) - dv, 0.0), self.v)
        self.w = math.copysign(max(abs(self.w) - dw, 0.0), self.w)

    def apply_command(self) -> None:
        """Give the command, with actuation noise (more on a wet floor), to the body."""
        v, w = self.v, self.w
        cid = self.scene.cid
        if v == 0.0 and w == 0.0:
            pb.resetBaseVelocity(self.scene.robot, (0, 0, 0), (0, 0, 0), physicsClientId=cid)
            return
        noise = self.layout.noise
        sig = noise.actuation + noise.wet_slip * self.floor.wetness_at(self.pose.x, self.pose.y)
        if sig > 0:
            v *= 1.0 + self.rng.gauss(0.0, sig)
            w *= 1.0 + self.rng.gauss(0.0, sig)
        yaw = self.pose.yaw
        pb.resetBaseVelocity(self.scene.robot, (v * math.cos(yaw), v * math.sin(yaw), 0.0), (0.0, 0.0, w),
                             physicsClientId=cid)

    def limits(self) -> tuple[float, float, float]:
        """(acceleration, angular acceleration, speed) limits at the robot now."""
        rb = self.spec
        load = self.hands.load_mass() if self.hands.grasps else 0.0
        a = min(rb.max_accel, rb.drive_force / (self.scene.robot_mass + load))
        p = self.pose
        mu = self.floor.friction_at(p.x, p.y)
        wet = self.floor.wetness_at(p.x, p.y)
        a_trac = rb.traction * mu * (1.0 - 0.75 * wet) * G
        a = min(a, a_trac)
        alpha = rb.turn_accel * a / rb.max_accel
        v = rb.max_speed / (1.0 + rb.carry_speed_factor * load)
        return a, alpha, v

    def free_ahead(self) -> float:
        """Laser scan: free distance ahead of the robot's front (within +-35 degrees)."""
        rb = self.spec
        p = self.pose
        radius = self.scene.robot_radius
        n = rb.laser_rays
        r0 = radius + 0.01
        froms, tos = [], []
        span = math.radians(35.0)
        for k in range(n):
            a = p.yaw - span + 2 * span * k / (n - 1)
            c, s = math.cos(a), math.sin(a)
            froms.append((p.x + r0 * c, p.y + r0 * s, LASER_Z))
            tos.append((p.x + rb.laser_range * c, p.y + rb.laser_range * s, LASER_Z))
        hits = pb.rayTestBatch(froms, tos, physicsClientId=self.scene.cid)
        L = rb.laser_range - r0
        best = L
        for k, h in enumerate(hits):
            if h[0] >= 0:
                # distance along the heading direction from the front of the robot
                a = -span + 2 * span * k / (n - 1)
                d = h[2] * L
                fwd = (d + r0) * math.cos(a) - radius
                lat = (d + r0) * abs(math.sin(a))
                if lat < radius + 0.05:
                    best = min(best, fwd)
        return best
