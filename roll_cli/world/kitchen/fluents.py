"""The kitchen's fluents and the world functions plans may call.

:func:`make_fluents` and :func:`make_functions` build the tables once per world; their
entries read the world's components at call time, so they stay valid across resets.
The seeded functions (``random_free_pose`` ...) draw from the world's function RNG.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import EvaluationError
from roll_cli.core.geometry import Pose, wrap_angle
from roll_cli.expr.compiler import Function
from roll_cli.expr.stdlib import as_pose
from roll_cli.world.kitchen.frames import from_base, trapezoid
from roll_cli.world.kitchen.grid import OccupancyGrid
from roll_cli.world.kitchen.layout import Layout, RobotSpec

if TYPE_CHECKING:
    from roll_cli.world.kitchen.world import KitchenWorld


def make_fluents(world: KitchenWorld) -> dict[str, Callable[[], Any]]:
    """The fluents of ``world`` by name: each a function of no arguments."""
    base, hands, person, floor, objects = world.base, world.hands, world.person, world.floor, world.objects
    scene = world.scene
    return {
        "robot": lambda: base.pose,
        "robot-velocity": lambda: abs(base.v_meas),
        "timestep": lambda: world.clock.time,
        "held-left": lambda: hands.held["left"],
        "held-right": lambda: hands.held["right"],
        "carrying": lambda: hands.held["left"] is not None or hands.held["right"] is not None,
        "load-mass": hands.load_mass,
        "person-in-kitchen": person.in_kitchen,
        "person": person.pose,
        "floor-wetness": lambda: floor.wetness_at(base.pose.x, base.pose.y),
        "objects": lambda: {n: objects.pose(n) for n in scene.obj_ids},
    }


def programmed_navigation_time(rb: RobotSpec, a: Pose, b: Pose) -> float:
    """The robot's programmed navigation-time prediction from pose ``a`` to ``b``, from its
    nominal parameters: turn towards the goal, drive the straight line with a trapezoidal
    speed profile, turn to the goal yaw."""
    d = math.hypot(b.x - a.x, b.y - a.y)
    t = 0.0
    if d > rb.goal_tolerance:
        head = math.atan2(b.y - a.y, b.x - a.x)
        t += trapezoid(abs(wrap_angle(head - a.yaw)), rb.max_turn_rate, rb.turn_accel)
        t += trapezoid(d, rb.max_speed, rb.max_accel)
        t += trapezoid(abs(wrap_angle(b.yaw - head)), rb.max_turn_rate, rb.turn_accel)
    else:
        t += trapezoid(abs(wrap_angle(b.yaw - a.yaw)), rb.max_turn_rate, rb.turn_accel)
    return t


def free_pose_in(rng: random.Random, grid: OccupancyGrid, x0: float, x1: float, y0: float,
                 y1: float) -> Pose | None:
    """A random pose where the robot fits, x uniform in [x0, x1] and y in [y0, y1], drawn
    from ``rng`` (None after 10000 tries)."""
    for _ in range(10000):
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if grid.is_free(x, y):
            return Pose(x, y, 0.0, rng.uniform(-math.pi, math.pi))
    return None


def random_free_pose_in(rng: random.Random, grid: OccupancyGrid, layout: Layout, x_range: Any = None,
                        y_range: Any = None) -> Pose:
    """A random free pose with x in ``x_range`` and y in ``y_range`` ([lo, hi] or None for
    the whole room), drawn from ``rng``."""
    W, D = layout.room.width, layout.room.depth
    x0, x1 = (0.0, W) if x_range is None else (float(x_range[0]), float(x_range[1]))
    y0, y1 = (0.0, D) if y_range is None else (float(y_range[0]), float(y_range[1]))
    pose = free_pose_in(rng, grid, x0, x1, y0, y1)
    if pose is None:
        raise EvaluationError(f"no free pose in x {[x0, x1]}, y {[y0, y1]}")
    return pose


def grid_free_poses(grid: OccupancyGrid, layout: Layout, step: Any, yaw: Any = 0.0) -> list[Pose]:
    """Free poses on a grid with ``step`` metres spacing covering the room."""
    st = float(step)
    if st < 0.1:
        raise EvaluationError("grid_free_poses(step) needs step >= 0.1 m")
    W, D = layout.room.width, layout.room.depth
    out = []
    nx, ny = int(W / st), int(D / st)
    ox, oy = (W - (nx - 1) * st) / 2, (D - (ny - 1) * st) / 2
    for i in range(nx):
        for j in range(ny):
            x, y = ox + i * st, oy + j * st
            if grid.is_free(x, y):
                out.append(Pose(x, y, 0.0, float(yaw)))
    return out


def make_functions(world: KitchenWorld) -> dict[str, Function]:
    """The world functions of ``world`` by name."""
    L = world.layout
    places = L.places
    zones = {z.name: z for z in L.zones}
    furn = {f.name: f for f in L.furniture}
    objects = world.objects

    def place_pose(name: Any) -> Pose:
        if name not in places:
            raise EvaluationError(f"unknown place {name!r} (known: {', '.join(sorted(places))})")
        return places[name]

    def is_place(x: Any) -> bool:
        return isinstance(x, str) and x in places

    def surface_pose(name: Any, dx: Any = 0.0, dy: Any = 0.0) -> Pose:
        if name not in furn:
            raise EvaluationError(f"unknown furniture {name!r}")
        f = furn[name]
        x, y = from_base(f.pose, float(dx), float(dy))
        return Pose(x, y, 0.0, f.pose.yaw)

    def place_offset(name: Any, forward: Any, left: Any = 0.0) -> Pose:
        p = place_pose(name)
        x, y = from_base(p, float(forward), float(left))
        return Pose(x, y, 0.0, p.yaw)

    def zone_pose(name: Any) -> Pose:
        if name not in zones:
            raise EvaluationError(f"unknown zone {name!r}")
        cx, cy = zones[name].center
        return Pose(cx, cy)

    def check_place(lits: list[Any]) -> str | None:
        if isinstance(lits[0], str) and lits[0] not in places:
            return f"unknown place {lits[0]!r} (known: {', '.join(sorted(places))})"
        return None

    def check_obj(lits: list[Any]) -> str | None:
        if isinstance(lits[0], str) and lits[0] not in objects.by_name:
            return f"unknown object {lits[0]!r}"
        return None

    F = Function
    return {
        "place_pose": F(place_pose, 1, 1, check=check_place, doc="pose where the robot stands at a place"),
        "is_place": F(is_place, 1, 1, doc="whether a value names a place"),
        "place_names": F(lambda: sorted(places), 0, 0, doc="all place names"),
        "object_pose": F(lambda n: objects.pose(objects.spec(n).name), 1, 1, check=check_obj,
                         doc="current pose of an object"),
        "object_mass": F(lambda n: objects.spec(n).mass, 1, 1, check=check_obj, doc="mass of an object in kg"),
        "object_type": F(lambda n: objects.spec(n).type, 1, 1, check=check_obj, doc="type of an object"),
        "object_location": F(lambda n: objects.spec(n).on, 1, 1, check=check_obj,
                             doc="furniture an object initially stands on"),
        "objects_of_type": F(lambda t: sorted(o.name for o in L.objects if o.type == t), 1, 1,
                             doc="names of the objects of a type"),
        "surface_pose": F(surface_pose, 1, 3, doc="surface_pose(furniture, dx, dy): point on its top"),
        "place_offset": F(place_offset, 2, 3, check=check_place,
                          doc="place_offset(place, forward, left): a point relative to a place's pose"),
        "zone_pose": F(zone_pose, 1, 1, doc="centre of a floor zone"),
        "zone_names": F(lambda: [z.name for z in L.zones], 0, 0, doc="floor zone names"),
        "zone_wetness": F(lambda n: world.floor.zone_wetness(n), 1, 1, doc="wetness 0..1 of a floor zone"),
        "random_free_pose": F(world.random_free_pose, 0, 0, doc="seeded random pose where the robot fits"),
        "random_free_pose_in": F(world.random_free_pose_in, 2, 2,
                                 doc="random_free_pose_in(x_range, y_range): seeded random free pose"),
        "grid_free_poses": F(world.grid_free_poses, 1, 2, doc="grid_free_poses(step, yaw=0): free poses on a grid"),
        "is_free_pose": F(lambda q: world.grid.is_free(as_pose(q).x, as_pose(q).y), 1, 1,
                          doc="whether the robot fits at a pose"),
        "programmed_navigation_time": F(world.programmed_navigation_time, 2, 2,
                                        doc="programmed navigation-time prediction (s)"),
    }
