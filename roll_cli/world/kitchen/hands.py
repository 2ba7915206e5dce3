"""The robot's hands: which object each holds, the grasps (fixed constraints moved along
a lift-over-lower path), and which action has each arm busy."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from roll_cli.core.geometry import wrap_angle
from roll_cli.world.kitchen._pybullet import import_pybullet
from roll_cli.world.kitchen.frames import HOLD, G, SimClock, quat, yaw_of
from roll_cli.world.kitchen.objects import Objects
from roll_cli.world.kitchen.scene import Scene

if TYPE_CHECKING:
    from roll_cli.world.kitchen.actions import KitchenAction

pb = import_pybullet()

#: A point in the base frame and a yaw relative to the base.
Placement = tuple[tuple[float, float, float], float]


@dataclass(frozen=True, slots=True)
class Grasp:
    """One held object: the constraint that holds it and where the hand moves it.

    Attributes:
        constraint: The pybullet constraint id.
        hand: ``left``, ``right`` or ``both``.
        held: Whether the object is held (the grasp exists from attaching to detaching).
        moving: Whether the hand is moving the object from ``start`` to ``target``.
        force: The constraint's maximum force (N).
        start: Where the move starts (base frame, relative yaw).
        target: Where the move ends.
        t0: Simulated time the move began.
        duration: Seconds the move takes (at least one tick).
        height: The object's height (the lift clears it).
    """

    constraint: int
    hand: str
    held: bool
    moving: bool
    force: float
    start: Placement
    target: Placement
    t0: float
    duration: float
    height: float


class Hands:
    """The left and right hands.

    Args:
        scene: The scene (robot and object body ids).
        objects: The objects (their specs).
        clock: The world's simulation clock.

    Attributes:
        held: Object held by each hand (``left``, ``right``), or None.
        grasps: The grasp of each attached object, by object name.
        busy: The action using each arm, or None.
    """

    def __init__(self, scene: Scene, objects: Objects, clock: SimClock) -> None:
        self.scene = scene
        self.objects = objects
        self.clock = clock
        self.held: dict[str, str | None] = {"left": None, "right": None}
        self.grasps: dict[str, Grasp] = {}
        self.busy: dict[str, KitchenAction | None] = {"left": None, "right": None}

    def reset(self) -> None:
        """Empty hands, free arms."""
        self.held = {"left": None, "right": None}
        self.grasps = {}
        self.busy = {"left": None, "right": None}

    def holds(self, name: str, hands: Sequence[str] = ("left", "right")) -> bool:
        """Whether one of ``hands`` holds object ``name``."""
        return any(self.held[h] == name for h in hands)

    def load_mass(self) -> float:
        """Total mass of the held objects (kg)."""
        return sum(self.objects.by_name[g].mass for g in self.grasps if self.grasps[g].held)

    def release_arms(self, action: KitchenAction) -> None:
        """Free the arms ``action`` had busy."""
        for h, a in self.busy.items():
            if a is action:
                self.busy[h] = None

    def attach(self, name: str, hand: str, duration: float) -> None:
        """Fix object ``name`` to the base where it is and start moving it to the hold
        position of ``hand`` over ``duration`` seconds."""
        cid = self.scene.cid
        robot = self.scene.robot
        bid = self.scene.obj_ids[name]
        pos, orn = pb.getBasePositionAndOrientation(bid, physicsClientId=cid)
        bpos, born = pb.getBasePositionAndOrientation(robot, physicsClientId=cid)
        inv_p, inv_o = pb.invertTransform(bpos, born)
        rel_p, rel_o = pb.multiplyTransforms(inv_p, inv_o, pos, orn)
        pb.changeDynamics(bid, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP, physicsClientId=cid)
        pb.changeDynamics(bid, -1, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=cid)
        pb.setCollisionFilterPair(robot, bid, -1, -1, 0, physicsClientId=cid)
        mass = self.objects.by_name[name].mass
        c = pb.createConstraint(bid, -1, robot, -1, pb.JOINT_FIXED, (0, 0, 0), (0, 0, 0), rel_p,
                                childFrameOrientation=rel_o, physicsClientId=cid)
        force = 60.0 + 4.0 * G * mass
        pb.changeConstraint(c, rel_p, jointChildFrameOrientation=rel_o, maxForce=force, physicsClientId=cid)
        rel_yaw = yaw_of(rel_o)
        self.grasps[name] = Grasp(constraint=c, hand=hand, held=True, moving=True, force=force,
                                  start=(rel_p, rel_yaw), target=(HOLD[hand], rel_yaw),
                                  t0=self.clock.time, duration=max(duration, self.clock.dt),
                                  height=self.objects.by_name[name].size[2])

    def move_to(self, name: str, target: Placement, duration: float) -> None:
        """Start moving held object ``name`` from where its constraint is now to ``target``."""
        g = self.grasps[name]
        cur = pb.getConstraintInfo(g.constraint, physicsClientId=self.scene.cid)
        rel_p = tuple(cur[7])
        rel_yaw = yaw_of(cur[9])
        self.grasps[name] = replace(g, moving=True, start=(rel_p, rel_yaw), target=target, t0=self.clock.time,
                                    duration=max(duration, self.clock.dt))

    def stop(self, name: str) -> None:
        """The hand holding ``name`` stops where it is."""
        self.grasps[name] = replace(self.grasps[name], moving=False)

    def step(self) -> None:
        """Move each moving grasp one tick along its path (before physics)."""
        for g in self.grasps.values():
            if g.moving:
                self._move(g)

    def _move(self, g: Grasp) -> None:
        clock = self.clock
        s = min(1.0, (clock.time + clock.dt - g.t0) / g.duration)
        (p0, y0), (p1, y1) = g.start, g.target
        # the hand lifts first, moves over, then lowers (never drags across an edge)
        top = max(p0[2], p1[2]) + 0.04 + 0.5 * g.height
        if s < 0.25:
            u = s / 0.25
            pos = (p0[0], p0[1], p0[2] + (top - p0[2]) * u)
        elif s < 0.8:
            u = (s - 0.25) / 0.55
            pos = (p0[0] + (p1[0] - p0[0]) * u, p0[1] + (p1[1] - p0[1]) * u, top)
        else:
            u = (s - 0.8) / 0.2
            pos = (p1[0], p1[1], top + (p1[2] - top) * u)
        yaw = y0 + wrap_angle(y1 - y0) * min(s / 0.8, 1.0)
        pb.changeConstraint(g.constraint, pos, jointChildFrameOrientation=quat(yaw), maxForce=g.force,
                            physicsClientId=self.scene.cid)

    def detach(self, name: str) -> None:
        """Remove the grasp of ``name``: the object is free again (and wakes up)."""
        g = self.grasps.pop(name)
        cid = self.scene.cid
        pb.removeConstraint(g.constraint, physicsClientId=cid)
        bid = self.scene.obj_ids[name]
        pb.changeDynamics(bid, -1, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING, physicsClientId=cid)
        pb.changeDynamics(bid, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP, physicsClientId=cid)
        pb.setCollisionFilterPair(self.scene.robot, self.scene.obj_ids[name], -1, -1, 1, physicsClientId=cid)
        for h in ("left", "right"):
            if self.held[h] == name:
                self.held[h] = None
