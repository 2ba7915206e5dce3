"""The kitchen's primitive registry: one table of :class:`Primitive` entries, each its
:class:`~roll_cli.world.base.PrimitiveSpec` and the starter that checks the arguments and
returns the running (or already failed) action. :meth:`KitchenWorld.start` dispatches
through :data:`PRIMITIVES`; :meth:`KitchenWorld.primitives` lists its specs.

A starter raises ``KeyError`` (missing argument), ``EvaluationError``, ``TypeError`` or
``ValueError`` for bad arguments; the world turns those into a ``bad-argument`` failure.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.core.geometry import wrap_angle
from roll_cli.expr.stdlib import as_pose
from roll_cli.world.base import PrimitiveSpec
from roll_cli.world.kitchen.actions import KitchenAction, Navigate, Timed
from roll_cli.world.kitchen.frames import BASE_Z, SHOULDER, from_base, to_base

if TYPE_CHECKING:
    from roll_cli.world.kitchen.world import KitchenWorld

WIPE_RATE = 0.3  # m^2 per second
WIPE_REACH = 0.8  # m from the robot to the zone's edge
PERCEIVE_TIME = 0.5  # s for a camera frame and detection

#: A primitive's starter: (world, arguments) -> the action.
Starter = Callable[["KitchenWorld", Mapping[str, Any]], KitchenAction]


@dataclass(frozen=True, slots=True)
class Primitive:
    """One entry of the registry: what plans see, and how the world starts it."""

    spec: PrimitiveSpec
    start: Starter


def start_navigate(world: KitchenWorld, args: Mapping[str, Any]) -> KitchenAction:
    """``navigate(goal)``: a pose or a place name; the base must not be navigating already."""
    goal = args["goal"]
    if isinstance(goal, str) and goal in world.layout.places:
        goal = world.layout.places[goal]
    goal = as_pose(goal)
    base = world.base
    if base.navigation is not None:
        return KitchenAction(world).fail(FailureClass.RESOURCE_BUSY, "the base is already navigating")
    nav = Navigate(world, goal)
    if nav.status is ActionStatus.RUNNING:
        base.navigation = nav
    return nav


def _hands_of(hand: Any) -> list[str]:
    """The hands a ``hand`` argument uses."""
    if hand not in ("left", "right", "both"):
        raise ValueError(f"hand must be 'left', 'right' or 'both', not {hand!r}")
    return ["left", "right"] if hand == "both" else [hand]


def start_grip(world: KitchenWorld, args: Mapping[str, Any]) -> KitchenAction:
    """``grip(object, hand='right')``: reach, close the hand, lift to the hold position."""
    spec = world.objects.spec(args["object"])
    hand = args.get("hand", "right")
    hands = _hands_of(hand)
    grip = world.hands
    act = Timed(world, "grip")
    name = spec.name
    if name in grip.grasps:
        return act.fail(FailureClass.HAND_BUSY, f"{name} is already held")
    for h in hands:
        if grip.held[h] is not None or grip.busy[h] is not None:
            return act.fail(FailureClass.HAND_BUSY, f"the {h} hand is busy")
    p = world.base.pose
    op = world.objects.pose(name)
    sx, sy = from_base(p, SHOULDER[hand][0], SHOULDER[hand][1])
    sz = BASE_Z + SHOULDER[hand][2]
    d = math.sqrt((op.x - sx) ** 2 + (op.y - sy) ** 2 + (op.z - sz) ** 2)
    approach = abs(wrap_angle(math.atan2(op.y - p.y, op.x - p.x) - p.yaw))
    rb = world.robot
    for h in hands:
        grip.busy[h] = act
    reach_t = min(d, rb.reach) / rb.arm_speed
    if d > rb.reach:
        return act.start_phases([(0.3 + reach_t, lambda a: a.fail(
            FailureClass.GRIP_OUT_OF_REACH, f"{name} is {d:.2f} m from the {hand} shoulder, reach {rb.reach} m"))])
    if approach > rb.approach_tolerance:
        return act.start_phases([(0.3 + 0.5 * reach_t, lambda a: a.fail(
            FailureClass.GRIP_BAD_APPROACH,
            f"{name} is {math.degrees(approach):.0f} deg off the robot's heading "
            f"(tolerance {math.degrees(rb.approach_tolerance):.0f} deg)"))])
    if spec.mass > rb.max_single_hand_mass and hand != "both":
        return act.start_phases([(reach_t + rb.arm_base_time, None), (0.8, lambda a: a.fail(
            FailureClass.GRIP_TOO_HEAVY,
            f"{name} weighs {spec.mass} kg; one hand lifts at most {rb.max_single_hand_mass} kg"))])
    lift_t = d / rb.arm_speed * (1.0 + 0.15 * spec.mass)

    def attach(a: KitchenAction) -> None:
        grip.attach(name, hand, lift_t)

    def done(a: KitchenAction) -> None:
        grip.stop(name)
        for h in hands:
            grip.held[h] = name
        a.succeed(name)

    def cancel(a: KitchenAction) -> None:
        if name in grip.grasps and not grip.holds(name, hands):
            grip.detach(name)

    return act.start_phases([(reach_t, None), (rb.arm_base_time, attach), (lift_t, done)], on_cancel=cancel)


def start_release(world: KitchenWorld, args: Mapping[str, Any]) -> KitchenAction:
    """``release(object, goal)``: move a held object to a goal pose and open the hand."""
    spec = world.objects.spec(args["object"])
    goal = as_pose(args["goal"])
    name = spec.name
    grip = world.hands
    act = Timed(world, "release")
    g = grip.grasps.get(name)
    if g is None or not grip.holds(name):
        return act.fail(FailureClass.NOT_HOLDING, f"the robot does not hold {name}")
    hand = g.hand
    hands = _hands_of(hand)
    p = world.base.pose
    z = goal.z if goal.z > 0 else world.surface_height(goal.x, goal.y) + spec.size[2] / 2 + 0.004
    sx, sy = from_base(p, SHOULDER[hand][0], SHOULDER[hand][1])
    d = math.sqrt((goal.x - sx) ** 2 + (goal.y - sy) ** 2 + (z - BASE_Z - SHOULDER[hand][2]) ** 2)
    approach = abs(wrap_angle(math.atan2(goal.y - p.y, goal.x - p.x) - p.yaw))
    rb = world.robot
    if d > rb.reach or approach > rb.approach_tolerance:
        return act.fail(FailureClass.PLACE_UNREACHABLE,
                        f"goal ({goal.x:.2f}, {goal.y:.2f}, {z:.2f}) is {d:.2f} m from the {hand} shoulder "
                        f"and {math.degrees(approach):.0f} deg off the heading")
    for h in hands:
        grip.busy[h] = act
    # goal in the base frame, with a little seeded placing error
    sig = 0.004
    rng = world.base.rng
    gx, gy = goal.x + rng.gauss(0.0, sig), goal.y + rng.gauss(0.0, sig)
    lx, ly = to_base(p, gx, gy)
    move_t = d / rb.arm_speed * (1.0 + 0.15 * spec.mass)
    grip.move_to(name, ((lx, ly, z - BASE_Z), wrap_angle(goal.yaw - p.yaw)), move_t)

    def open_gripper(a: KitchenAction) -> None:
        grip.detach(name)

    def done(a: KitchenAction) -> None:
        a.succeed(world.objects.pose(name))

    def cancel(a: KitchenAction) -> None:
        if name in grip.grasps:  # still held: the arm stops where it is
            grip.stop(name)

    return act.start_phases([(move_t, None), (0.5 * rb.arm_base_time, open_gripper), (d / rb.arm_speed, done)],
                            on_cancel=cancel)


def start_perceive(world: KitchenWorld, args: Mapping[str, Any]) -> KitchenAction:
    """``perceive(type)``: the visible objects of a type, nearest first (each may be missed)."""
    typ = args["type"]
    if not isinstance(typ, str):
        raise ValueError(f"type must be text, not {typ!r}")
    act = Timed(world, "perceive")

    def look(a: KitchenAction) -> None:
        seen = world.visible_objects(typ)
        miss = world.layout.noise.perception_miss
        seen = [n for n in seen if world.perception_rng.random() >= miss]
        if not seen:
            a.fail(FailureClass.OBJECT_NOT_VISIBLE, f"no {typ} is visible from here")
        else:
            a.succeed(seen)

    return act.start_phases([(PERCEIVE_TIME, look)])


def start_wipe(world: KitchenWorld, args: Mapping[str, Any]) -> KitchenAction:
    """``wipe(zone)``: wipe a floor zone within reach; it is wet while and after."""
    name = args["zone"]
    zones = world.layout.zones
    zone = next((z for z in zones if z.name == name), None)
    if zone is None:
        raise ValueError(f"unknown zone {name!r} (known: {', '.join(z.name for z in zones)})")
    act = Timed(world, "wipe")
    p = world.base.pose
    x0, y0, x1, y1 = zone.rect
    dx = max(x0 - p.x, 0.0, p.x - x1)
    dy = max(y0 - p.y, 0.0, p.y - y1)
    if math.hypot(dx, dy) > WIPE_REACH:
        return act.fail(FailureClass.PLACE_UNREACHABLE, f"zone {name} is {math.hypot(dx, dy):.2f} m away")
    dur = zone.area / WIPE_RATE
    floor = world.floor
    floor.start_wiping(name, dur)

    def done(a: KitchenAction) -> None:
        floor.finish_wiping(name)
        a.succeed(name)

    def cancel(a: KitchenAction) -> None:
        floor.stop_wiping(name)

    return act.start_phases([(dur, done)], on_cancel=cancel)


#: The registry: every primitive of the kitchen, in the order ``primitives()`` lists them.
PRIMITIVES: Mapping[str, Primitive] = MappingProxyType({
    "navigate": Primitive(PrimitiveSpec("navigate", ("goal",), {}, "drive the base to a goal pose"), start_navigate),
    "grip": Primitive(PrimitiveSpec("grip", ("object", "hand"), {"hand": "right"},
                                    "grip an object with the left, right or both hands"), start_grip),
    "release": Primitive(PrimitiveSpec("release", ("object", "goal"), {}, "put a held object down at a goal pose"),
                         start_release),
    "perceive": Primitive(PrimitiveSpec("perceive", ("type",), {}, "the visible objects of a type, nearest first"),
                          start_perceive),
    "wipe": Primitive(PrimitiveSpec("wipe", ("zone",), {}, "wipe a floor zone, making it wet for a while"),
                      start_wipe),
})

