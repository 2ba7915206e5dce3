"""A small deterministic kinematic world for unit tests and benchmarks.

Like Gymnasium's toy environments: a point robot on a plane, two hands, a few objects and
places, rectangular obstacles and a scripted person. It implements
:class:`roll_cli.world.base.World` exactly, so plans written for the kitchen (which use
``navigate``, ``grip``, ``release``) run here too, fast and without pybullet. Time only
moves in :meth:`ToyWorld.step`; every action takes a whole number of ticks computed from
its work (distance / speed, grip and release times).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.core.errors import EvaluationError
from roll_cli.core.geometry import Pose, bearing, distance
from roll_cli.expr.compiler import Function
from roll_cli.expr.stdlib import as_pose
from roll_cli.world.base import PrimitiveSpec

_EPS = 1e-9
_FLUENTS = frozenset({"robot", "time", "timestep", "carrying", "held-left", "held-right",
                      "person-in-kitchen", "robot-velocity", "load-mass", "objects"})

#: Named places of the default layout.
DEFAULT_PLACES: dict[str, Pose] = {
    "start": Pose(0.0, 0.0),
    "counter": Pose(2.0, 0.0),
    "table": Pose(2.0, 3.0, 0.0, math.pi / 2),
    "sink": Pose(-1.0, 2.0),
    "door": Pose(4.0, -1.0),
}
#: Objects of the default layout: name -> (pose, mass in kg).
DEFAULT_OBJECTS: dict[str, tuple[Pose, float]] = {
    "cup": (Pose(2.5, 0.0, 0.9), 0.3),
    "plate": (Pose(2.5, 0.3, 0.9), 0.6),
    "pot": (Pose(-1.3, 2.0, 0.9), 2.5),
    "anvil": (Pose(2.6, -0.3, 0.9), 50.0),
}


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned rectangular obstacle on the floor (metres)."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float

    def contains(self, x: float, y: float) -> bool:
        """Whether the point is inside (or on the border of) the box."""
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max


class ToyAction:
    """A running toy primitive (see :class:`roll_cli.world.base.Action`).

    Attributes:
        name: The primitive.
        status: RUNNING until it succeeds or fails.
        result: Its value once it succeeded.
        failure_class: Failure class once it failed.
        failure_message: Detail once it failed.
        resources: The resources it holds (``base``, ``left``, ``right``).
    """

    __slots__ = ("_step", "failure_class", "failure_message", "name", "resources", "result", "status",
                 "ticks_left", "world")

    def __init__(self, world: ToyWorld, name: str, resources: tuple[str, ...] = ()) -> None:
        self.world = world
        self.name = name
        self.status = ActionStatus.RUNNING
        self.result: Any = None
        self.failure_class: str | None = None
        self.failure_message: str | None = None
        self.resources = resources
        self.ticks_left = 0
        self._step: Any = None

    def succeed(self, result: Any = None) -> None:
        """End successfully."""
        self.status = ActionStatus.SUCCEEDED
        self.result = result
        self.world._release(self)

    def fail(self, cls: str, msg: str) -> None:
        """End with a failure."""
        self.status = ActionStatus.FAILED
        self.failure_class = str(cls)
        self.failure_message = msg
        self.world._release(self)

    def cancel(self) -> None:
        """Stop at once (the robot brakes); the action is not advanced again."""
        if self.status is ActionStatus.RUNNING:
            self.status = ActionStatus.FAILED
            self.failure_class = "cancelled"
            self.failure_message = "cancelled"
            self.world._release(self)


class ToyWorld:
    """A deterministic point robot on a plane.

    Args:
        dt: Simulated seconds per tick.
        speed: Driving speed in m/s.
        start: The robot's pose after reset.
        places: Named places (``place_pose``); defaults to :data:`DEFAULT_PLACES`.
        objects: Objects: name -> (pose, mass); defaults to :data:`DEFAULT_OBJECTS`.
        obstacles: Rectangles the robot cannot enter.
        person_schedule: ``(t_on, t_off)`` intervals of simulated time in which the
            fluent ``person-in-kitchen`` is true.
        grip_time: Seconds a grip takes.
        release_time: Seconds a release takes.
        reach: Furthest distance (m) from the robot at which it can grip or release.
        max_mass: Heaviest object (kg) it can lift.
        name: The world's name.

    Primitives: ``move(goal)`` and its alias ``navigate(goal)``, ``grip(object, hand)``,
    ``release(object, goal)``, ``beep()`` (one tick), ``count(n)`` (n ticks).
    Fluents: ``robot`` (Pose), ``time`` and ``timestep`` (simulated seconds), ``carrying``,
    ``held-left``, ``held-right``, ``person-in-kitchen``, ``robot-velocity``, ``load-mass``
    (kg held), ``objects`` (name -> pose).
    Functions: ``place_pose(name)``, ``is_place(x)``, ``object_pose(name)``,
    ``object_mass(name)``, ``programmed_navigation_time(start, goal)``.
    """

    def __init__(self, dt: float = 0.1, speed: float = 1.0, *, start: Pose | None = None,
                 places: Mapping[str, Pose] | None = None,
                 objects: Mapping[str, tuple[Pose, float]] | None = None,
                 obstacles: Iterable[Box] = (), person_schedule: Iterable[tuple[float, float]] = (),
                 grip_time: float = 1.0, release_time: float = 0.5, reach: float = 1.0,
                 max_mass: float = 5.0, name: str = "toy") -> None:
        if dt <= 0 or speed <= 0:
            raise ValueError("dt and speed must be positive")
        self.name = name
        self.dt = float(dt)
        self.speed = float(speed)
        self.start_pose = start or Pose(0.0, 0.0)
        self.places = dict(DEFAULT_PLACES if places is None else places)
        self.initial_objects = dict(DEFAULT_OBJECTS if objects is None else objects)
        self.obstacles = tuple(obstacles)
        self.person_schedule = tuple((float(a), float(b)) for a, b in person_schedule)
        self.grip_time = float(grip_time)
        self.release_time = float(release_time)
        self.reach = float(reach)
        self.max_mass = float(max_mass)
        self._primitives = {
            "move": PrimitiveSpec("move", ("goal",), doc="drive to a pose at `speed`"),
            "navigate": PrimitiveSpec("navigate", ("goal",), doc="alias of move"),
            "grip": PrimitiveSpec("grip", ("object", "hand"), {"hand": "right"}, doc="grip an object"),
            "release": PrimitiveSpec("release", ("object", "goal"), doc="put a held object down"),
            "beep": PrimitiveSpec("beep", (), doc="takes one tick"),
            "count": PrimitiveSpec("count", ("n",), doc="takes n ticks"),
        }
        self._functions = {
            "place_pose": Function(self._place_pose, 1, 1, doc="the pose of a named place"),
            "is_place": Function(lambda x: isinstance(x, str) and x in self.places, 1, 1,
                                 doc="whether x names a place"),
            "object_pose": Function(self._object_pose, 1, 1, doc="the current pose of an object"),
            "object_mass": Function(self._object_mass, 1, 1, doc="the mass of an object (kg)"),
            "programmed_navigation_time": Function(self._nav_time, 2, 2,
                                                   doc="distance / speed between two poses"),
        }
        self.reset(0)

    # ---------------------------------------------------------------- protocol
    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""
        return round(self._ticks * self.dt, 9)

    def reset(self, seed: int) -> None:
        """Initial state (the toy world is noise-free; the seed is only recorded)."""
        self.seed = seed
        self._ticks = 0
        self.robot = self.start_pose
        self.velocity = 0.0
        self.objects = {n: p for n, (p, _m) in self.initial_objects.items()}
        self.masses = {n: m for n, (_p, m) in self.initial_objects.items()}
        self.held: dict[str, str | None] = {"left": None, "right": None}
        self._busy: dict[str, ToyAction] = {}
        self._actions: list[ToyAction] = []

    def fluent(self, name: str) -> Any:
        """Current value of a fluent; ``KeyError`` for unknown names."""
        if name == "robot":
            return self.robot
        if name == "time":
            return self.time
        if name == "timestep":  # as in the kitchen and the paper: the simulated time
            return self.time
        if name == "carrying":
            return self.held["left"] is not None or self.held["right"] is not None
        if name == "held-left":
            return self.held["left"]
        if name == "held-right":
            return self.held["right"]
        if name == "person-in-kitchen":
            t = self.time
            return any(a - _EPS <= t < b - _EPS for a, b in self.person_schedule)
        if name == "robot-velocity":
            return self.velocity
        if name == "load-mass":
            return sum(self.masses[o] for o in self.held.values() if o is not None)
        if name == "objects":
            return dict(self.objects)
        raise KeyError(name)

    def fluent_names(self) -> frozenset[str]:
        """All fluent names."""
        return _FLUENTS

    def primitives(self) -> Mapping[str, PrimitiveSpec]:
        """The primitives by name."""
        return self._primitives

    def functions(self) -> Mapping[str, Function]:
        """The world's functions by name."""
        return self._functions

    def close(self) -> None:
        """Nothing to release."""

    def start(self, primitive: str, args: Mapping[str, Any]) -> ToyAction:
        """Start a primitive; bad arguments give an action that has already failed."""
        spec = self._primitives.get(primitive)
        a = ToyAction(self, primitive)
        if spec is None:
            a.fail(FailureClass.BAD_ARGUMENT, f"unknown primitive {primitive!r}")
            return a
        full = dict(spec.defaults)
        full.update(args)
        missing = [p for p in spec.params if p not in full]
        extra = [p for p in full if p not in spec.params]
        if missing or extra:
            a.fail(FailureClass.BAD_ARGUMENT, f"{primitive}: missing {missing}, unknown {extra}")
            return a
        try:
            getattr(self, "_start_" + primitive)(a, full)
        except (EvaluationError, TypeError, ValueError, KeyError) as exc:
            if a.status is ActionStatus.RUNNING:
                a.fail(FailureClass.BAD_ARGUMENT, f"{primitive}: {exc}")
        if a.status is ActionStatus.RUNNING:
            self._actions.append(a)
        return a

    def step(self) -> None:
        """Advance every running action by one tick, then the clock."""
        self._ticks += 1
        if self._actions:
            for a in list(self._actions):
                if a.status is ActionStatus.RUNNING:
                    a._step(a)
            self._actions = [a for a in self._actions if a.status is ActionStatus.RUNNING]
        if "base" not in self._busy:
            self.velocity = 0.0

    # ---------------------------------------------------------------- internals
    def _release(self, a: ToyAction) -> None:
        for r in a.resources:
            if self._busy.get(r) is a:
                del self._busy[r]
                if r == "base":
                    self.velocity = 0.0

    def _claim(self, a: ToyAction, *resources: str) -> bool:
        for r in resources:
            if r in self._busy:
                a.fail(FailureClass.RESOURCE_BUSY, f"{a.name}: the {r} is busy with {self._busy[r].name}")
                return False
        a.resources = resources
        for r in resources:
            self._busy[r] = a
        return True

    def _blocked(self, x: float, y: float) -> Box | None:
        for b in self.obstacles:
            if b.contains(x, y):
                return b
        return None

    def _timed(self, a: ToyAction, seconds: float, done: Any) -> None:
        a.ticks_left = max(0, math.ceil(seconds / self.dt - _EPS))
        if a.ticks_left == 0:
            done(a)
            return

        def step(act: ToyAction) -> None:
            act.ticks_left -= 1
            if act.ticks_left <= 0:
                done(act)

        a._step = step

    def _start_move(self, a: ToyAction, args: Mapping[str, Any]) -> None:
        g = args["goal"]
        goal = self.places[g] if isinstance(g, str) and g in self.places else as_pose(g)
        if not self._claim(a, "base"):
            return
        step_len = self.speed * self.dt
        origin = self.robot
        total = distance(origin, goal)
        heading = bearing(origin, goal)
        cos_h, sin_h = math.cos(heading), math.sin(heading)
        done = 0

        def step(act: ToyAction) -> None:
            # positions from the start of the action, not accumulated: no drift
            nonlocal done
            done += 1
            travelled = done * step_len
            arrived = travelled >= total - _EPS
            if arrived:
                nx, ny, yaw = goal.x, goal.y, goal.yaw
            else:
                nx, ny, yaw = origin.x + travelled * cos_h, origin.y + travelled * sin_h, heading
            box = self._blocked(nx, ny)
            if box is not None:
                act.fail(FailureClass.NAVIGATION_BLOCKED,
                         f"{act.name}: an obstacle blocks the way at ({nx:.2f}, {ny:.2f})")
                return
            before = self.robot
            self.robot = Pose(nx, ny, 0.0, yaw)
            self.velocity = distance(before, self.robot) / self.dt
            for hand in ("left", "right"):
                obj = self.held[hand]
                if obj is not None:
                    self.objects[obj] = Pose(nx, ny, 1.0, yaw)
            if arrived:
                act.succeed(self.robot)

        a._step = step
        if distance(self.robot, goal) <= _EPS:
            self.robot = Pose(goal.x, goal.y, 0.0, goal.yaw)
            a.succeed(self.robot)

    _start_navigate = _start_move

    def _start_grip(self, a: ToyAction, args: Mapping[str, Any]) -> None:
        obj, hand = args["object"], args["hand"]
        if hand not in ("left", "right"):
            a.fail(FailureClass.BAD_ARGUMENT, f"grip: hand must be 'left' or 'right', not {hand!r}")
            return
        if obj not in self.objects:
            a.fail(FailureClass.OBJECT_NOT_FOUND, f"grip: there is no object {obj!r}")
            return
        if self.held[hand] is not None:
            a.fail(FailureClass.HAND_BUSY, f"grip: the {hand} hand holds {self.held[hand]!r}")
            return
        if obj in self.held.values():
            a.fail(FailureClass.HAND_BUSY, f"grip: {obj!r} is already held")
            return
        if distance(self.robot, self.objects[obj]) > self.reach + _EPS:
            a.fail(FailureClass.GRIP_OUT_OF_REACH, f"grip: {obj!r} is out of reach")
            return
        if self.masses[obj] > self.max_mass:
            a.fail(FailureClass.GRIP_TOO_HEAVY, f"grip: {obj!r} weighs {self.masses[obj]} kg")
            return
        if not self._claim(a, hand):
            return

        def done(act: ToyAction) -> None:
            self.held[hand] = obj
            self.objects[obj] = Pose(self.robot.x, self.robot.y, 1.0, self.robot.yaw)
            act.succeed(obj)

        self._timed(a, self.grip_time, done)

    def _start_release(self, a: ToyAction, args: Mapping[str, Any]) -> None:
        obj = args["object"]
        goal = as_pose(self.places[args["goal"]] if isinstance(args["goal"], str)
                       and args["goal"] in self.places else args["goal"])
        hand = next((h for h, o in self.held.items() if o == obj), None)
        if hand is None:
            a.fail(FailureClass.NOT_HOLDING, f"release: the robot does not hold {obj!r}")
            return
        if distance(self.robot, goal) > self.reach + _EPS:
            a.fail(FailureClass.PLACE_UNREACHABLE, "release: the goal is out of reach")
            return
        if not self._claim(a, hand):
            return

        def done(act: ToyAction) -> None:
            self.held[hand] = None
            self.objects[obj] = goal
            act.succeed(goal)

        self._timed(a, self.release_time, done)

    def _start_beep(self, a: ToyAction, args: Mapping[str, Any]) -> None:
        self._timed(a, self.dt, lambda act: act.succeed(None))

    def _start_count(self, a: ToyAction, args: Mapping[str, Any]) -> None:
        n = args["n"]
        if isinstance(n, bool) or not isinstance(n, int | float) or n < 0 or n != int(n):
            a.fail(FailureClass.BAD_ARGUMENT, f"count: n must be a whole number >= 0, not {n!r}")
            return
        a.ticks_left = int(n)
        if a.ticks_left == 0:
            a.succeed(0)
            return

        def step(act: ToyAction) -> None:
            act.ticks_left -= 1
            if act.ticks_left <= 0:
                act.succeed(int(n))

        a._step = step

    def _place_pose(self, name: Any) -> Pose:
        try:
            return self.places[name]
        except (KeyError, TypeError):
            raise EvaluationError(f"unknown place {name!r} (known: {', '.join(sorted(self.places))})") from None

    def _object_pose(self, name: Any) -> Pose:
        try:
            return self.objects[name]
        except (KeyError, TypeError):
            raise EvaluationError(f"unknown object {name!r}") from None

    def _object_mass(self, name: Any) -> float:
        try:
            return self.masses[name]
        except (KeyError, TypeError):
            raise EvaluationError(f"unknown object {name!r}") from None

    def _nav_time(self, start: Any, goal: Any) -> float:
        return distance(as_pose(start), as_pose(goal)) / self.speed


__all__ = ["DEFAULT_OBJECTS", "DEFAULT_PLACES", "Box", "ToyAction", "ToyWorld"]
