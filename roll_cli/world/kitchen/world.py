"""The pybullet kitchen world: a thin composition of its components.

:class:`KitchenWorld` implements the :class:`~roll_cli.world.base.World` protocol on top
of:

- :mod:`.scene` -- builds the room, furniture, objects, robot and person (body ids);
- :mod:`.mobile_base` -- the robot base: pose, velocity command, brake, limits, laser;
- :mod:`.hands` -- the hands and their :class:`~.hands.Grasp` records;
- :mod:`.person` -- the person and its walking schedule;
- :mod:`.floor` -- floor zones: friction and wetness;
- :mod:`.objects` -- object specs, poses, what the camera sees;
- :mod:`.fluents` -- the fluents and the world functions;
- :mod:`.primitives` -- the primitive registry the world dispatches through;
- :mod:`.actions` -- the actions' base class and its override points.

pybullet is imported by those modules only; :mod:`roll_cli.world.kitchen` imports this
module lazily. Every pybullet call passes ``physicsClientId`` explicitly: there is no
global client.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Mapping
from typing import Any

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.core.errors import EvaluationError
from roll_cli.core.geometry import Pose
from roll_cli.expr.compiler import Function
from roll_cli.expr.stdlib import as_pose
from roll_cli.world.base import PrimitiveSpec
from roll_cli.world.kitchen import fluents
from roll_cli.world.kitchen._pybullet import import_pybullet
from roll_cli.world.kitchen.actions import KitchenAction
from roll_cli.world.kitchen.floor import Floor
from roll_cli.world.kitchen.frames import SimClock
from roll_cli.world.kitchen.grid import OccupancyGrid
from roll_cli.world.kitchen.hands import Hands
from roll_cli.world.kitchen.layout import Layout
from roll_cli.world.kitchen.mobile_base import RobotBase
from roll_cli.world.kitchen.objects import Objects
from roll_cli.world.kitchen.person import Person, Walker
from roll_cli.world.kitchen.primitives import PRIMITIVES
from roll_cli.world.kitchen.scene import Scene

pb = import_pybullet()


class KitchenWorld:
    """A kitchen simulated in pybullet (implements :class:`roll_cli.world.base.World`).

    Args:
        layout: The loaded world layout.
        gui: Open the pybullet GUI instead of running headless (DIRECT).

    Attributes:
        scene: The pybullet bodies.
        base: The robot's mobile base.
        hands: The robot's hands.
        person: The person (``person_radius`` its radius).
        floor: The floor zones.
        objects: The movable objects.
        grid: The occupancy grid the planner uses (obstacles inflated by the robot's
            radius and clearance).
        robot_radius: Circumscribed radius of the base's collision geometry in the floor
            plane (from the URDF); ``robot_mass`` its mass.
        perception_rng: The seeded stream perception draws its misses from.
    """

    def __init__(self, layout: Layout, *, gui: bool = False) -> None:
        self.layout = layout
        self.name = layout.name
        ph = layout.physics
        self.dt: float = ph.control_dt
        self.time_step = ph.time_step
        self.substeps = max(1, round(ph.control_dt / ph.time_step))
        self.robot = layout.robot
        self._cid = pb.connect(pb.GUI if gui else pb.DIRECT)
        self._closed = False
        try:
            self._setup()
        except BaseException:  # a URDF pybullet cannot load, an unsupported base shape, ...
            self.close()
            raise

    def _setup(self) -> None:
        layout = self.layout
        self.person_radius = layout.person.radius if layout.person else 0.25
        self.scene = Scene(layout, self._cid)
        self.scene.build()  # once to read the robot's geometry from its URDF
        self.robot_radius = self.scene.robot_radius
        self.robot_mass = self.scene.robot_mass
        self.grid = OccupancyGrid(layout, self.robot_radius + self.robot.clearance)
        self.clock = SimClock(self.dt)
        self.objects = Objects(layout, self.scene)
        self.floor = Floor(layout, self.clock)
        self.hands = Hands(self.scene, self.objects, self.clock)
        self.base = RobotBase(layout, self.scene, self.floor, self.hands, self.dt)
        self.person = Person(layout, self.scene, self.base, self.person_radius)
        self._functions = fluents.make_functions(self)
        self._primitives: dict[str, PrimitiveSpec] = {n: p.spec for n, p in PRIMITIVES.items()}
        self._fluents: dict[str, Callable[[], Any]] = fluents.make_fluents(self)
        self._fluent_names = frozenset(self._fluents)
        self.reset(0)

    @property
    def wall_segments(self) -> list[tuple[float, float, float, float]]:
        """(x0, y0, x1, y1) of each wall box."""
        return self.scene.wall_segments

    # ------------------------------------------------------------------ World protocol
    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""
        return self.clock.time

    def reset(self, seed: int) -> None:
        """Rebuild the scene and seed every noise stream from ``seed``."""
        self.seed = int(seed)
        self.scene.build()
        actuation = random.Random(f"{seed}/actuation")
        self.perception_rng = random.Random(f"{seed}/perception")
        self._fn_rng = random.Random(f"{seed}/functions")
        self.scene.spawn_objects(random.Random(f"{seed}/placement"))
        self.clock.tick = 0
        self._actions: list[KitchenAction] = []
        self.base.reset(actuation)
        self.hands.reset()
        self.floor.reset()
        self._walker = Walker(self.person, self.clock, random.Random(f"{seed}/person"))
        self.base.read_state()

    def fluent(self, name: str) -> Any:
        """Current value of fluent ``name``."""
        return self._fluents[name]()

    def fluent_names(self) -> frozenset[str]:
        """All fluent names."""
        return self._fluent_names

    def primitives(self) -> Mapping[str, PrimitiveSpec]:
        """The primitive actions by name."""
        return self._primitives

    def functions(self) -> Mapping[str, Function]:
        """The world functions expressions may call."""
        return self._functions

    def start(self, primitive: str, args: Mapping[str, Any]) -> KitchenAction:
        """Start a primitive (dispatched through :data:`~.primitives.PRIMITIVES`); bad
        arguments give an action that has already failed."""
        entry = PRIMITIVES.get(primitive)
        if entry is None:
            return KitchenAction(self).fail(FailureClass.BAD_ARGUMENT, f"unknown primitive {primitive!r}")
        try:
            action = entry.start(self, args)
        except KeyError as exc:
            return KitchenAction(self).fail(FailureClass.BAD_ARGUMENT, f"{primitive}: missing argument {exc}")
        except (EvaluationError, TypeError, ValueError) as exc:
            return KitchenAction(self).fail(FailureClass.BAD_ARGUMENT, f"{primitive}: {exc}")
        if action.status is ActionStatus.RUNNING:
            self._actions.append(action)
        return action

    def step(self) -> None:
        """Advance one control tick: controllers, then ``substeps`` physics steps."""
        cid = self._cid
        base = self.base
        for a in tuple(self._actions):
            a.control()
        if base.navigation is None:
            base.brake()
        base.apply_command()
        self._walker.control()
        self.hands.step()
        for _ in range(self.substeps):
            pb.stepSimulation(physicsClientId=cid)
        self.clock.tick += 1
        base.read_state()
        for a in list(self._actions):
            a.after()

    def action_ended(self, action: KitchenAction) -> None:
        """Bookkeeping when ``action`` succeeds, fails or is cancelled: it is not advanced
        again, and the base and arms it used are free (called by the action)."""
        if action in self._actions:
            self._actions.remove(action)
        if self.base.navigation is action:
            self.base.navigation = None
        self.hands.release_arms(action)

    def close(self) -> None:
        """Disconnect from pybullet."""
        if not self._closed:
            pb.disconnect(physicsClientId=self._cid)
            self._closed = True

    def __enter__(self) -> KitchenWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ queries and functions
    def visible_objects(self, typ: str | None = None) -> list[str]:
        """Objects (of a type) in the camera's field of view and range and not occluded
        (a ray from the camera hits them first), nearest first. Held objects count."""
        rb = self.robot
        return self.objects.visible(self.base.pose, rb.camera_range, rb.camera_fov, self.hands.grasps, typ)

    def surface_height(self, x: float, y: float) -> float:
        """Height of the surface at floor point (x, y): a furniture top or the floor."""
        return self.objects.surface_height(x, y)

    def programmed_navigation_time(self, start: Any, goal: Any) -> float:
        """The robot's programmed navigation-time prediction, from its nominal parameters:
        turn towards the goal, drive the straight line with trapezoidal speed profile,
        turn to the goal yaw. Never fitted to experience."""
        return fluents.programmed_navigation_time(self.robot, self._pose_arg(start), self._pose_arg(goal))

    def _pose_arg(self, v: Any) -> Pose:
        """A pose-like value or a place name, as a Pose."""
        if isinstance(v, str) and v in self.layout.places:
            return self.layout.places[v]
        return as_pose(v)

    def random_free_pose(self) -> Pose:
        """A uniformly random pose where the robot fits (seeded from the world's RNG)."""
        W, D = self.layout.room.width, self.layout.room.depth
        pose = fluents.free_pose_in(self._fn_rng, self.grid, 0.0, W, 0.0, D)
        if pose is None:
            raise EvaluationError("no free pose found")
        return pose

    def random_free_pose_in(self, x_range: Any = None, y_range: Any = None) -> Pose:
        """A random free pose with x in ``x_range`` and y in ``y_range`` ([lo, hi] or None
        for the whole room), seeded from the world's RNG."""
        return fluents.random_free_pose_in(self._fn_rng, self.grid, self.layout, x_range, y_range)

    def grid_free_poses(self, step: Any, yaw: Any = 0.0) -> list[Pose]:
        """Free poses on a grid with ``step`` metres spacing covering the room."""
        return fluents.grid_free_poses(self.grid, self.layout, step, yaw)
