"""The person who walks in and out of the kitchen: where the robot senses it, and its
schedule with a simple walking controller (velocity commands)."""

from __future__ import annotations

import math
import random

from roll_cli.core.geometry import Pose
from roll_cli.world.kitchen._pybullet import import_pybullet
from roll_cli.world.kitchen.frames import SimClock, yaw_of
from roll_cli.world.kitchen.layout import Layout
from roll_cli.world.kitchen.mobile_base import RobotBase
from roll_cli.world.kitchen.scene import Scene

pb = import_pybullet()


class Person:
    """The person as the world and the robot see it.

    Args:
        layout: The world layout (the person's spec, the room).
        scene: The scene (the person's body, -1 without one).
        base: The robot's base (the laser senses the person near it).
        radius: The person's radius (m).
    """

    def __init__(self, layout: Layout, scene: Scene, base: RobotBase, radius: float) -> None:
        self.layout = layout
        self.scene = scene
        self.base = base
        self.radius = radius

    @property
    def present(self) -> bool:
        """Whether the world has a person body."""
        return self.scene.person >= 0

    def in_kitchen(self) -> bool:
        """Whether the person is inside the room."""
        if self.scene.person < 0:
            return False
        p = self.pose()
        return 0.0 <= p.x <= self.layout.room.width and 0.0 <= p.y <= self.layout.room.depth

    def pose(self) -> Pose:
        """The person's pose (its outside spot, or far away, without a body)."""
        if self.scene.person < 0:
            o = self.layout.person.outside if self.layout.person else Pose(-10.0, -10.0)
            return Pose(o.x, o.y)
        pos, orn = pb.getBasePositionAndOrientation(self.scene.person, physicsClientId=self.scene.cid)
        return Pose(pos[0], pos[1], 0.0, yaw_of(orn))

    def xy_near(self, rng: float = 3.0) -> tuple[float, float] | None:
        """The person's position if the robot's laser can sense it (in the room and near)."""
        if self.scene.person < 0 or not self.in_kitchen():
            return None
        pp = self.pose()
        if math.hypot(pp.x - self.base.pose.x, pp.y - self.base.pose.y) > rng:
            return None
        return pp.x, pp.y

    def discs(self) -> list[tuple[float, float, float]]:
        """The sensed person as an obstacle disc (x, y, inflated radius) for the planner."""
        pp = self.xy_near()
        if pp is None:
            return []
        rb = self.layout.robot
        return [(pp[0], pp[1], self.radius + self.scene.robot_radius + rb.clearance + 0.1)]


class Walker:
    """The person's schedule and its simple walking controller (velocity commands).

    Args:
        person: The person.
        clock: The world's simulation clock.
        rng: Draws the schedule (absence and presence times, spots).
    """

    ACCEL = 1.0
    PATIENCE = 5.0

    def __init__(self, person: Person, clock: SimClock, rng: random.Random) -> None:
        self.person = person
        self.clock = clock
        self.rng = rng
        self.spec = person.layout.person
        self.v = (0.0, 0.0)
        self.route: list[Pose] = []
        self.mode = "outside"
        self.waited = 0.0
        if self.spec is None or not person.present:
            self.mode = "none"
            return
        self.t_next = rng.uniform(*self.spec.absent)

    def control(self) -> None:
        """Before physics: follow the schedule and set the person's velocity."""
        if self.mode == "none":
            return
        sp = self.spec
        assert sp is not None
        person = self.person
        clock = self.clock
        t = clock.time
        if self.mode == "outside" and t >= self.t_next:
            spot = sp.spots[self.rng.randrange(len(sp.spots))]
            self.route = [sp.door, spot]
            self.mode = "entering"
        elif self.mode == "staying" and t >= self.t_next:
            self.route = [sp.door, sp.outside]
            self.mode = "leaving"
        vx, vy = 0.0, 0.0
        pp = person.pose()
        if self.route:
            tgt = self.route[0]
            dx, dy = tgt.x - pp.x, tgt.y - pp.y
            d = math.hypot(dx, dy)
            if d < 0.05:
                self.route.pop(0)
                if not self.route:
                    if self.mode == "entering":
                        self.mode = "staying"
                        self.t_next = t + self.rng.uniform(*sp.present)
                    else:
                        self.mode = "outside"
                        self.t_next = t + self.rng.uniform(*sp.absent)
            else:
                speed = min(sp.speed, math.sqrt(2 * self.ACCEL * d))
                ux, uy = dx / d, dy / d
                # keep clear of the robot: slow down and step aside when it is close ahead
                rp = person.base.pose
                rx, ry = rp.x - pp.x, rp.y - pp.y
                rd = math.hypot(rx, ry)
                near = sp.radius + person.scene.robot_radius + 0.35
                if rd < near and (rx * ux + ry * uy) > 0:
                    self.waited += clock.dt
                    k = (near - rd) / near
                    # sidestep perpendicular to the robot's direction, on the goal's side
                    sx, sy = -ry / rd, rx / rd
                    if sx * ux + sy * uy < 0:
                        sx, sy = -sx, -sy
                    ux, uy = ux * (1 - k) + 2.0 * k * (sx - rx / rd), uy * (1 - k) + 2.0 * k * (sy - ry / rd)
                    n = math.hypot(ux, uy) or 1.0
                    ux, uy = ux / n, uy / n
                    speed *= 0.4
                    if self.waited > self.PATIENCE and self.mode == "entering":
                        # give up this visit and walk back out
                        self.route = [sp.door, sp.outside]
                        self.mode = "leaving"
                        self.waited = 0.0
                else:
                    self.waited = 0.0
                vx, vy = ux * speed, uy * speed
        ox, oy = self.v
        dv = self.ACCEL * clock.dt
        vx = ox + max(min(vx - ox, dv), -dv)
        vy = oy + max(min(vy - oy, dv), -dv)
        self.v = (vx, vy)
        pb.resetBaseVelocity(person.scene.person, (vx, vy, 0.0), (0.0, 0.0, 0.0), physicsClientId=person.scene.cid)
