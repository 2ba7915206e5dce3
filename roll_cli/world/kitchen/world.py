"""The pybullet kitchen world: scene, robot, person, floor zones, primitives, fluents, functions.

pybullet is imported here only; :mod:`roll_cli.world.kitchen` imports this module lazily.
Every pybullet call passes ``physicsClientId`` explicitly: there is no global client.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Mapping
from typing import Any

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.core.errors import EvaluationError
from roll_cli.core.geometry import Pose, wrap_angle
from roll_cli.expr.compiler import Function
from roll_cli.expr.stdlib import as_pose
from roll_cli.world.base import PrimitiveSpec, WorldError
from roll_cli.world.kitchen._pybullet import import_pybullet
from roll_cli.world.kitchen.actions import KitchenAction, Navigate, Timed
from roll_cli.world.kitchen.grid import OccupancyGrid
from roll_cli.world.kitchen.layout import Layout, ObjectSpec

pb = import_pybullet()

G = 9.81
#: Hold positions of the hands in the base frame (base origin is 0.55 m above the floor).
HOLD = {"left": (0.12, 0.14, 0.5), "right": (0.12, -0.14, 0.5), "both": (0.14, 0.0, 0.5)}
#: Shoulders in the base frame.
SHOULDER = {"left": (0.2, 0.2, 0.35), "right": (0.2, -0.2, 0.35), "both": (0.2, 0.0, 0.35)}
BASE_Z = 0.55
CAMERA_Z = 1.35
LASER_Z = 0.3
WIPE_RATE = 0.3  # m^2 per second
WIPE_REACH = 0.8  # m from the robot to the zone's edge
PERCEIVE_TIME = 0.5  # s for a camera frame and detection


def _shapes(shape: str, size: Any, color: Any, cid: int) -> tuple[int, int]:
    """Collision and visual shape of a furniture piece or an object: a cylinder
    (diameter, diameter, height) or a box (x, y, z extents)."""
    if shape == "cylinder":
        col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=size[0] / 2, height=size[2], physicsClientId=cid)
        vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=size[0] / 2, length=size[2], rgbaColor=color,
                                   physicsClientId=cid)
    else:
        half = [v / 2 for v in size]
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=color, physicsClientId=cid)
    return col, vis


def _load_robot(layout: Layout, pos: list[float], orn: tuple[float, float, float, float], cid: int) -> int:
    """``loadURDF`` of the layout's robot description.

    Raises:
        WorldError: pybullet cannot load it (naming the URDF, the layout and, for a file
            that is not well-formed XML, the line).
    """
    urdf = str(layout.robot.urdf)
    try:
        return int(pb.loadURDF(urdf, pos, orn, physicsClientId=cid))
    except pb.error as exc:
        problem, line = _urdf_problem(layout.robot.urdf)
        said = str(exc).strip().rstrip(".") or type(exc).__name__
        raise WorldError(f"pybullet cannot load the robot description ({said}): {problem} "
                         f"(robot.urdf of world {layout.file})", file=urdf, line=line) from None


def _urdf_problem(path: Any) -> tuple[str, int | None]:
    """Why a URDF pybullet refused is wrong, as far as an XML parser can tell: not
    well-formed XML (with its line), no ``<robot>`` root, no ``<link>``."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, _col = getattr(exc, "position", (None, None))
        return f"not well-formed XML ({exc})", line
    except OSError as exc:
        return f"cannot read it ({exc.strerror or exc})", None
    if root.tag != "robot":
        return f"not a URDF: the root element is <{root.tag}>, not <robot>", None
    if root.find("link") is None:
        return "not a valid URDF: no <link> element", None
    return "not a valid URDF (pybullet prints its reason on the terminal)", None


def _base_radius(body: int, urdf: str, cid: int) -> float:
    """The circumscribed radius, in the floor plane, of the robot base's collision
    geometry around the base's origin: what the planner inflates obstacles by and the
    laser and the contact checks measure from.

    Supported: cylinders (pybullet loads them as convex meshes), meshes, boxes, spheres
    and capsules, each with its ``<origin>``, and several of them on the base link.

    Raises:
        WorldError: The base link has no collision geometry, or one of another type.
    """
    shapes = pb.getCollisionShapeData(body, -1, physicsClientId=cid)
    if not shapes:
        raise WorldError("the robot's base link has no <collision> geometry; the world needs its footprint "
                         "(a cylinder, box, sphere, capsule or mesh)", file=urdf)
    radius = 0.0
    for i, sh in enumerate(shapes):
        geom, dims, pos, orn = int(sh[2]), sh[3], sh[5], sh[6]
        extra = 0.0
        if geom == pb.GEOM_MESH:  # vertices in the base frame, origin and scale applied
            _n, verts = pb.getMeshData(body, -1, collisionShapeIndex=i, physicsClientId=cid)
            pts = [(float(v[0]), float(v[1])) for v in verts]
        elif geom == pb.GEOM_BOX:
            hx, hy, hz = (float(d) / 2 for d in dims)
            pts = [_local_to_base(pos, orn, (sx * hx, sy * hy, sz * hz))
                   for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
        elif geom == pb.GEOM_SPHERE:
            pts, extra = [(float(pos[0]), float(pos[1]))], float(dims[0])
        elif geom in (pb.GEOM_CAPSULE, pb.GEOM_CYLINDER):  # (length, radius); the axis is local z
            half = float(dims[0]) / 2
            pts, extra = [_local_to_base(pos, orn, (0.0, 0.0, z)) for z in (-half, half)], float(dims[1])
        else:
            raise WorldError(f"the robot's base has a collision shape of pybullet geometry type {geom}, which "
                             "the world does not support (use a cylinder, box, sphere, capsule or mesh)", file=urdf)
        if not pts:
            raise WorldError("the robot's base collision mesh has no vertices", file=urdf)
        radius = max(radius, max(math.hypot(x, y) for x, y in pts) + extra)
    if not radius > 0.0:
        raise WorldError("the robot's base collision geometry has no extent in the floor plane", file=urdf)
    return round(radius, 6)  # float32 mesh vertices: keep the grid's inflation reproducible


def _local_to_base(pos: Any, orn: Any, p: tuple[float, float, float]) -> tuple[float, float]:
    """(x, y) in the base frame of point ``p`` of a collision shape's frame ``(pos, orn)``."""
    m = pb.getMatrixFromQuaternion(orn)
    return (float(pos[0]) + m[0] * p[0] + m[1] * p[1] + m[2] * p[2],
            float(pos[1]) + m[3] * p[0] + m[4] * p[1] + m[5] * p[2])


def _yaw_of(q: tuple[float, float, float, float]) -> float:
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def _to_base(p: Pose, x: float, y: float) -> tuple[float, float]:
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    dx, dy = x - p.x, y - p.y
    return c * dx + s * dy, -s * dx + c * dy


def _from_base(p: Pose, lx: float, ly: float) -> tuple[float, float]:
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    return p.x + c * lx - s * ly, p.y + s * lx + c * ly


class KitchenWorld:
    """A kitchen simulated in pybullet (implements :class:`roll_cli.world.base.World`).

    Args:
        layout: The loaded world layout.
        gui: Open the pybullet GUI instead of running headless (DIRECT).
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
        #: Circumscribed radius of the base's collision geometry in the floor plane (from the URDF).
        self.robot_radius = 0.0
        self.robot_mass = 0.0
        self.person_radius = layout.person.radius if layout.person else 0.25
        self._build()  # once to read the robot's geometry from its URDF
        self.grid = OccupancyGrid(layout, self.robot_radius + self.robot.clearance)
        self._objects_by_name: dict[str, ObjectSpec] = {o.name: o for o in layout.objects}
        self._functions = self._make_functions()
        self._primitives = {
            "navigate": PrimitiveSpec("navigate", ("goal",), {}, "drive the base to a goal pose"),
            "grip": PrimitiveSpec("grip", ("object", "hand"), {"hand": "right"},
                                  "grip an object with the left, right or both hands"),
            "release": PrimitiveSpec("release", ("object", "goal"), {}, "put a held object down at a goal pose"),
            "perceive": PrimitiveSpec("perceive", ("type",), {}, "the visible objects of a type, nearest first"),
            "wipe": PrimitiveSpec("wipe", ("zone",), {}, "wipe a floor zone, making it wet for a while"),
        }
        self._fluents: dict[str, Callable[[], Any]] = {
            "robot": lambda: self._pose,
            "robot-velocity": lambda: abs(self._v_meas),
            "timestep": lambda: self.time,
            "held-left": lambda: self._held["left"],
            "held-right": lambda: self._held["right"],
            "carrying": lambda: self._held["left"] is not None or self._held["right"] is not None,
            "load-mass": self._load_mass,
            "person-in-kitchen": self._person_in_kitchen,
            "person": self._person_pose,
            "floor-wetness": lambda: self._wetness_at(self._pose.x, self._pose.y),
            "objects": lambda: {n: self._object_pose(n) for n in self._obj_ids},
        }
        self._fluent_names = frozenset(self._fluents)
        self.reset(0)

    # ------------------------------------------------------------------ building
    def _build(self) -> None:
        cid = self._cid
        L = self.layout
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0, 0, -G, physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.time_step, numSolverIterations=L.physics.solver_iterations,
                                     deterministicOverlappingPairs=1, physicsClientId=cid)
        pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=cid)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
        self._floor = pb.createMultiBody(0, plane, physicsClientId=cid)
        pb.changeDynamics(self._floor, -1, lateralFriction=L.room.floor_friction, physicsClientId=cid)
        self._static: dict[str, int] = {}
        self._build_walls()
        for f in L.furniture:
            col, vis = _shapes(f.shape, f.size, f.color, cid)
            self._static[f.name] = pb.createMultiBody(0, col, vis, [f.pose.x, f.pose.y, f.size[2] / 2],
                                                      _quat(f.pose.yaw), physicsClientId=cid)
        s = L.robot.start
        self._robot = _load_robot(L, [s.x, s.y, BASE_Z], _quat(s.yaw), cid)
        if not self.robot_radius:  # the first build: read the robot's geometry
            self.robot_radius = _base_radius(self._robot, str(L.robot.urdf), cid)
            self.robot_mass = float(pb.getDynamicsInfo(self._robot, -1, physicsClientId=cid)[0])
        pb.changeDynamics(self._robot, -1, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0,
                          linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                          activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=cid)
        self._person = -1
        if L.person is not None and L.person.enabled:
            r = L.person.radius
            col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=1.7, physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=1.7, rgbaColor=(0.9, 0.7, 0.5, 1),
                                       physicsClientId=cid)
            o = L.person.outside
            self._person = pb.createMultiBody(70.0, col, vis, [o.x, o.y, 0.85], physicsClientId=cid)
            pb.changeDynamics(self._person, -1, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0,
                              linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                              activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=cid)

    def _build_walls(self) -> None:
        cid = self._cid
        room = self.layout.room
        t, h = room.wall_thickness, room.wall_height
        W, D = room.width, room.depth
        # (x0, y0, x1, y1) of each wall segment, with the door cut out
        walls = {"south": (-t, -t, W + t, 0.0), "north": (-t, D, W + t, D + t),
                 "west": (-t, 0.0, 0.0, D), "east": (W, 0.0, W + t, D)}
        segs = []
        door = room.door
        for name, (x0, y0, x1, y1) in walls.items():
            if door is not None and door.wall == name:
                a, b = door.center - door.width / 2, door.center + door.width / 2
                if name in ("south", "north"):
                    segs += [(x0, y0, a, y1), (b, y0, x1, y1)]
                else:
                    segs += [(x0, y0, x1, a), (x0, b, x1, y1)]
            else:
                segs.append((x0, y0, x1, y1))
        self._walls = []
        for x0, y0, x1, y1 in segs:
            if x1 - x0 <= 1e-6 or y1 - y0 <= 1e-6:
                continue
            half = [(x1 - x0) / 2, (y1 - y0) / 2, h / 2]
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.85, 0.85, 0.8, 1),
                                       physicsClientId=cid)
            self._walls.append(pb.createMultiBody(0, col, vis, [(x0 + x1) / 2, (y0 + y1) / 2, h / 2],
                                                  physicsClientId=cid))
        self.wall_segments = [s for s in segs if s[2] - s[0] > 1e-6 and s[3] - s[1] > 1e-6]

    def _spawn_objects(self, rng: random.Random) -> None:
        cid = self._cid
        L = self.layout
        sigma = L.noise.placement
        self._obj_ids: dict[str, int] = {}
        self._obj_names: dict[int, str] = {}
        for o in L.objects:
            fur = L.furniture_named(o.on)
            dx = o.offset[0] + (rng.gauss(0.0, sigma) if sigma > 0 else 0.0)
            dy = o.offset[1] + (rng.gauss(0.0, sigma) if sigma > 0 else 0.0)
            dyaw = rng.gauss(0.0, 0.1) if sigma > 0 else 0.0
            # keep the object on the top
            dx = max(min(dx, fur.size[0] / 2 - 0.02), -fur.size[0] / 2 + 0.02)
            dy = max(min(dy, fur.size[1] / 2 - 0.02), -fur.size[1] / 2 + 0.02)
            c, s = math.cos(fur.pose.yaw), math.sin(fur.pose.yaw)
            x, y = fur.pose.x + c * dx - s * dy, fur.pose.y + s * dx + c * dy
            z = fur.top + o.size[2] / 2
            col, vis = _shapes(o.shape, o.size, o.color, cid)
            bid = pb.createMultiBody(o.mass, col, vis, [x, y, z], _quat(fur.pose.yaw + dyaw), physicsClientId=cid)
            pb.changeDynamics(bid, -1, lateralFriction=0.8, activationState=pb.ACTIVATION_STATE_SLEEP,
                              physicsClientId=cid)
            self._obj_ids[o.name] = bid
            self._obj_names[bid] = o.name

    # ------------------------------------------------------------------ World protocol
    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""
        return self._tick * self.dt

    def reset(self, seed: int) -> None:
        """Rebuild the scene and seed every noise stream from ``seed``."""
        self.seed = int(seed)
        self._build()
        self._rng = random.Random(f"{seed}/actuation")
        self._perc_rng = random.Random(f"{seed}/perception")
        self._fn_rng = random.Random(f"{seed}/functions")
        self._spawn_objects(random.Random(f"{seed}/placement"))
        self._tick = 0
        self._actions: list[KitchenAction] = []
        self._nav: Navigate | None = None
        self._v = 0.0
        self._w = 0.0
        self._v_meas = 0.0
        self._held: dict[str, str | None] = {"left": None, "right": None}
        self._grasp: dict[str, dict[str, Any]] = {}  # object -> {cid, hand, rel, target, ...}
        self._arm_busy: dict[str, KitchenAction | None] = {"left": None, "right": None}
        self._wet: dict[str, tuple[float, float]] = {}  # zone -> (t_wet, level at t_wet)
        self._wiping: dict[str, tuple[float, float]] = {}  # zone -> (t0, duration)
        self._person_state = _PersonState(self, random.Random(f"{seed}/person"))
        s = self.robot.start
        self._pose = Pose(s.x, s.y, 0.0, s.yaw)
        self._read_state()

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
        """Start a primitive; bad arguments give an action that has already failed."""
        try:
            if primitive == "navigate":
                action = self._start_navigate(args)
            elif primitive == "grip":
                action = self._start_grip(args)
            elif primitive == "release":
                action = self._start_release(args)
            elif primitive == "perceive":
                action = self._start_perceive(args)
            elif primitive == "wipe":
                action = self._start_wipe(args)
            else:
                return KitchenAction(self).fail(FailureClass.BAD_ARGUMENT, f"unknown primitive {primitive!r}")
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
        for a in tuple(self._actions):
            a.control()
        if self._nav is None:
            self._brake()
        self._apply_base_command()
        self._person_state.control()
        for g in self._grasp.values():
            if g["moving"]:
                self._move_grasp(g)
        for _ in range(self.substeps):
            pb.stepSimulation(physicsClientId=cid)
        self._tick += 1
        self._read_state()
        for a in list(self._actions):
            a.after()

    def close(self) -> None:
        """Disconnect from pybullet."""
        if not self._closed:
            pb.disconnect(physicsClientId=self._cid)
            self._closed = True

    def __enter__(self) -> KitchenWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ state
    def _read_state(self) -> None:
        pos, orn = pb.getBasePositionAndOrientation(self._robot, physicsClientId=self._cid)
        lin, _ = pb.getBaseVelocity(self._robot, physicsClientId=self._cid)
        self._pose = Pose(pos[0], pos[1], 0.0, _yaw_of(orn))
        self._v_meas = math.hypot(lin[0], lin[1])

    def _finished(self, action: KitchenAction) -> None:
        if action in self._actions:
            self._actions.remove(action)
        if self._nav is action:
            self._nav = None
        for h, a in self._arm_busy.items():
            if a is action:
                self._arm_busy[h] = None

    def _command(self, v: float, w: float) -> None:
        self._v, self._w = v, w

    def _hold_still(self) -> None:
        self._v = self._w = 0.0
        pb.resetBaseVelocity(self._robot, (0, 0, 0), (0, 0, 0), physicsClientId=self._cid)

    def _brake(self) -> None:
        a_lim, alpha_lim, _ = self._limits()
        dv, dw = a_lim * self.dt, alpha_lim * self.dt
        self._v = math.copysign(max(abs(self._v) - dv, 0.0), self._v)
        self._w = math.copysign(max(abs(self._w) - dw, 0.0), self._w)

    def _apply_base_command(self) -> None:
        v, w = self._v, self._w
        if v == 0.0 and w == 0.0:
            pb.resetBaseVelocity(self._robot, (0, 0, 0), (0, 0, 0), physicsClientId=self._cid)
            return
        sig = self.layout.noise.actuation + self.layout.noise.wet_slip * self._wetness_at(self._pose.x, self._pose.y)
        if sig > 0:
            v *= 1.0 + self._rng.gauss(0.0, sig)
            w *= 1.0 + self._rng.gauss(0.0, sig)
        yaw = self._pose.yaw
        pb.resetBaseVelocity(self._robot, (v * math.cos(yaw), v * math.sin(yaw), 0.0), (0.0, 0.0, w),
                             physicsClientId=self._cid)

    def _load_mass(self) -> float:
        return sum(self._objects_by_name[g].mass for g in self._grasp if self._grasp[g]["held"])

    def _friction_at(self, x: float, y: float) -> float:
        """Friction coefficient of the floor at (x, y): the lowest of the zones there, else the floor's."""
        mus = [z.friction for z in self.layout.zones if z.contains(x, y)]
        return min(mus) if mus else self.layout.room.floor_friction

    def _wetness_at(self, x: float, y: float) -> float:
        if not self._wet and not self._wiping:
            return 0.0
        best = 0.0
        for z in self.layout.zones:
            if z.contains(x, y):
                best = max(best, self._zone_wetness(z.name))
        return best

    def _zone_wetness(self, name: str) -> float:
        t = self.time
        if name in self._wiping:
            t0, dur = self._wiping[name]
            return min(1.0, (t - t0) / dur) if dur > 0 else 1.0
        if name not in self._wet:
            return 0.0
        t_wet, level = self._wet[name]
        zone = next(z for z in self.layout.zones if z.name == name)
        return max(0.0, level - (t - t_wet) / zone.drying_time)

    def _limits(self) -> tuple[float, float, float]:
        """(acceleration, angular acceleration, speed) limits at the robot now."""
        rb = self.robot
        load = self._load_mass() if self._grasp else 0.0
        a = min(rb.max_accel, rb.drive_force / (self.robot_mass + load))
        p = self._pose
        mu = self._friction_at(p.x, p.y)
        wet = self._wetness_at(p.x, p.y)
        a_trac = rb.traction * mu * (1.0 - 0.75 * wet) * G
        a = min(a, a_trac)
        alpha = rb.turn_accel * a / rb.max_accel
        v = rb.max_speed / (1.0 + rb.carry_speed_factor * load)
        return a, alpha, v

    def _free_ahead(self) -> float:
        """Laser scan: free distance ahead of the robot's front (within +-35 degrees)."""
        rb = self.robot
        p = self._pose
        n = rb.laser_rays
        r0 = self.robot_radius + 0.01
        froms, tos = [], []
        span = math.radians(35.0)
        for k in range(n):
            a = p.yaw - span + 2 * span * k / (n - 1)
            c, s = math.cos(a), math.sin(a)
            froms.append((p.x + r0 * c, p.y + r0 * s, LASER_Z))
            tos.append((p.x + rb.laser_range * c, p.y + rb.laser_range * s, LASER_Z))
        hits = pb.rayTestBatch(froms, tos, physicsClientId=self._cid)
        L = rb.laser_range - r0
        best = L
        for k, h in enumerate(hits):
            if h[0] >= 0:
                # distance along the heading direction from the front of the robot
                a = -span + 2 * span * k / (n - 1)
                d = h[2] * L
                fwd = (d + r0) * math.cos(a) - self.robot_radius
                lat = (d + r0) * abs(math.sin(a))
                if lat < self.robot_radius + 0.05:
                    best = min(best, fwd)
        return best

    def laser_scan(self) -> list[float]:
        """A full 360-degree laser scan: ranges in metres from the robot's centre."""
        rb = self.robot
        p = self._pose
        n = max(rb.laser_rays * 4, 8)
        r0 = self.robot_radius + 0.01
        froms, tos = [], []
        for k in range(n):
            a = p.yaw + 2 * math.pi * k / n
            froms.append((p.x + r0 * math.cos(a), p.y + r0 * math.sin(a), LASER_Z))
            tos.append((p.x + rb.laser_range * math.cos(a), p.y + rb.laser_range * math.sin(a), LASER_Z))
        hits = pb.rayTestBatch(froms, tos, physicsClientId=self._cid)
        return [r0 + h[2] * (rb.laser_range - r0) for h in hits]

    # ------------------------------------------------------------------ person
    def _person_in_kitchen(self) -> bool:
        if self._person < 0:
            return False
        p = self._person_pose()
        return 0.0 <= p.x <= self.layout.room.width and 0.0 <= p.y <= self.layout.room.depth

    def _person_pose(self) -> Pose:
        if self._person < 0:
            o = self.layout.person.outside if self.layout.person else Pose(-10.0, -10.0)
            return Pose(o.x, o.y)
        pos, orn = pb.getBasePositionAndOrientation(self._person, physicsClientId=self._cid)
        return Pose(pos[0], pos[1], 0.0, _yaw_of(orn))

    def _person_xy_near(self, rng: float = 3.0) -> tuple[float, float] | None:
        """The person's position if the robot's laser can sense it (in the room and near)."""
        if self._person < 0 or not self._person_in_kitchen():
            return None
        pp = self._person_pose()
        if math.hypot(pp.x - self._pose.x, pp.y - self._pose.y) > rng:
            return None
        return pp.x, pp.y

    def _person_discs(self, p: Pose) -> list[tuple[float, float, float]]:
        pp = self._person_xy_near()
        if pp is None:
            return []
        return [(pp[0], pp[1], self.person_radius + self.robot_radius + self.robot.clearance + 0.1)]

    # ------------------------------------------------------------------ objects
    def _object_pose(self, name: str) -> Pose:
        pos, orn = pb.getBasePositionAndOrientation(self._obj_ids[name], physicsClientId=self._cid)
        return Pose(pos[0], pos[1], pos[2], _yaw_of(orn))

    def _obj(self, name: Any) -> ObjectSpec:
        if not isinstance(name, str) or name not in self._objects_by_name:
            raise EvaluationError(f"unknown object {name!r} (known: {', '.join(sorted(self._objects_by_name))})")
        return self._objects_by_name[name]

    def surface_height(self, x: float, y: float) -> float:
        """Height of the surface at floor point (x, y): a furniture top or the floor."""
        h = 0.0
        for f in self.layout.furniture:
            if f.contains_xy(x, y):
                h = max(h, f.top)
        return h

    # ------------------------------------------------------------------ primitives
    def _start_navigate(self, args: Mapping[str, Any]) -> KitchenAction:
        goal = args["goal"]
        if isinstance(goal, str) and goal in self.layout.places:
            goal = self.layout.places[goal]
        goal = as_pose(goal)
        if self._nav is not None:
            return KitchenAction(self).fail(FailureClass.RESOURCE_BUSY, "the base is already navigating")
        nav = Navigate(self, goal)
        if nav.status is ActionStatus.RUNNING:
            self._nav = nav
        return nav

    def _hand_check(self, hand: Any) -> list[str]:
        if hand not in ("left", "right", "both"):
            raise ValueError(f"hand must be 'left', 'right' or 'both', not {hand!r}")
        return ["left", "right"] if hand == "both" else [hand]

    def _start_grip(self, args: Mapping[str, Any]) -> KitchenAction:
        spec = self._obj(args["object"])
        hand = args.get("hand", "right")
        hands = self._hand_check(hand)
        act = Timed(self, "grip")
        name = spec.name
        if name in self._grasp:
            return act.fail(FailureClass.HAND_BUSY, f"{name} is already held")
        for h in hands:
            if self._held[h] is not None or self._arm_busy[h] is not None:
                return act.fail(FailureClass.HAND_BUSY, f"the {h} hand is busy")
        p = self._pose
        op = self._object_pose(name)
        sx, sy = _from_base(p, SHOULDER[hand][0], SHOULDER[hand][1])
        sz = BASE_Z + SHOULDER[hand][2]
        d = math.sqrt((op.x - sx) ** 2 + (op.y - sy) ** 2 + (op.z - sz) ** 2)
        approach = abs(wrap_angle(math.atan2(op.y - p.y, op.x - p.x) - p.yaw))
        rb = self.robot
        for h in hands:
            self._arm_busy[h] = act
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
            self._attach(name, hand, lift_t)

        def done(a: KitchenAction) -> None:
            g = self._grasp[name]
            g["moving"] = False
            for h in hands:
                self._held[h] = name
            a.succeed(name)

        def cancel(a: KitchenAction) -> None:
            if name in self._grasp and not any(self._held[h] == name for h in hands):
                self._detach(name)

        act.cancel_cb = cancel  # type: ignore[attr-defined]
        return act.start_phases([(reach_t, None), (rb.arm_base_time, attach), (lift_t, done)])

    def _attach(self, name: str, hand: str, duration: float) -> None:
        cid = self._cid
        bid = self._obj_ids[name]
        pos, orn = pb.getBasePositionAndOrientation(bid, physicsClientId=cid)
        bpos, born = pb.getBasePositionAndOrientation(self._robot, physicsClientId=cid)
        inv_p, inv_o = pb.invertTransform(bpos, born)
        rel_p, rel_o = pb.multiplyTransforms(inv_p, inv_o, pos, orn)
        pb.changeDynamics(bid, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP, physicsClientId=cid)
        pb.changeDynamics(bid, -1, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=cid)
        pb.setCollisionFilterPair(self._robot, bid, -1, -1, 0, physicsClientId=cid)
        mass = self._objects_by_name[name].mass
        c = pb.createConstraint(bid, -1, self._robot, -1, pb.JOINT_FIXED, (0, 0, 0), (0, 0, 0), rel_p,
                                childFrameOrientation=rel_o, physicsClientId=cid)
        force = 60.0 + 4.0 * G * mass
        pb.changeConstraint(c, rel_p, jointChildFrameOrientation=rel_o, maxForce=force, physicsClientId=cid)
        rel_yaw = _yaw_of(rel_o)
        self._grasp[name] = {"cid": c, "hand": hand, "held": True, "moving": True, "force": force,
                             "from": (rel_p, rel_yaw), "to": (HOLD[hand], rel_yaw),
                             "t0": self.time, "dur": max(duration, self.dt),
                             "h": self._objects_by_name[name].size[2]}

    def _move_grasp(self, g: dict[str, Any]) -> None:
        s = min(1.0, (self.time + self.dt - g["t0"]) / g["dur"])
        (p0, y0), (p1, y1) = g["from"], g["to"]
        # the hand lifts first, moves over, then lowers (never drags across an edge)
        top = max(p0[2], p1[2]) + 0.04 + 0.5 * g["h"]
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
        pb.changeConstraint(g["cid"], pos, jointChildFrameOrientation=_quat(yaw), maxForce=g["force"],
                            physicsClientId=self._cid)

    def _detach(self, name: str) -> None:
        g = self._grasp.pop(name)
        pb.removeConstraint(g["cid"], physicsClientId=self._cid)
        bid = self._obj_ids[name]
        pb.changeDynamics(bid, -1, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING, physicsClientId=self._cid)
        pb.changeDynamics(bid, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP, physicsClientId=self._cid)
        pb.setCollisionFilterPair(self._robot, self._obj_ids[name], -1, -1, 1, physicsClientId=self._cid)
        for h in ("left", "right"):
            if self._held[h] == name:
                self._held[h] = None

    def _start_release(self, args: Mapping[str, Any]) -> KitchenAction:
        spec = self._obj(args["object"])
        goal = as_pose(args["goal"])
        name = spec.name
        act = Timed(self, "release")
        g = self._grasp.get(name)
        if g is None or not any(self._held[h] == name for h in ("left", "right")):
            return act.fail(FailureClass.NOT_HOLDING, f"the robot does not hold {name}")
        hand = g["hand"]
        hands = self._hand_check(hand)
        p = self._pose
        z = goal.z if goal.z > 0 else self.surface_height(goal.x, goal.y) + spec.size[2] / 2 + 0.004
        sx, sy = _from_base(p, SHOULDER[hand][0], SHOULDER[hand][1])
        d = math.sqrt((goal.x - sx) ** 2 + (goal.y - sy) ** 2 + (z - BASE_Z - SHOULDER[hand][2]) ** 2)
        approach = abs(wrap_angle(math.atan2(goal.y - p.y, goal.x - p.x) - p.yaw))
        rb = self.robot
        if d > rb.reach or approach > rb.approach_tolerance:
            return act.fail(FailureClass.PLACE_UNREACHABLE,
                            f"goal ({goal.x:.2f}, {goal.y:.2f}, {z:.2f}) is {d:.2f} m from the {hand} shoulder "
                            f"and {math.degrees(approach):.0f} deg off the heading")
        for h in hands:
            self._arm_busy[h] = act
        # goal in the base frame, with a little seeded placing error
        sig = 0.004
        gx, gy = goal.x + self._rng.gauss(0.0, sig), goal.y + self._rng.gauss(0.0, sig)
        lx, ly = _to_base(p, gx, gy)
        cur = pb.getConstraintInfo(g["cid"], physicsClientId=self._cid)
        rel_p = tuple(cur[7])
        rel_yaw = _yaw_of(cur[9])
        move_t = d / rb.arm_speed * (1.0 + 0.15 * spec.mass)
        g.update({"moving": True, "from": (rel_p, rel_yaw), "to": ((lx, ly, z - BASE_Z), wrap_angle(goal.yaw - p.yaw)),
                  "t0": self.time, "dur": max(move_t, self.dt)})

        def open_gripper(a: KitchenAction) -> None:
            self._detach(name)

        def done(a: KitchenAction) -> None:
            a.succeed(self._object_pose(name))

        def cancel(a: KitchenAction) -> None:
            if name in self._grasp:  # still held: the arm stops where it is
                self._grasp[name]["moving"] = False

        act.cancel_cb = cancel  # type: ignore[attr-defined]
        return act.start_phases([(move_t, None), (0.5 * rb.arm_base_time, open_gripper),
                                 (d / rb.arm_speed, done)])

    def _start_perceive(self, args: Mapping[str, Any]) -> KitchenAction:
        typ = args["type"]
        if not isinstance(typ, str):
            raise ValueError(f"type must be text, not {typ!r}")
        act = Timed(self, "perceive")

        def look(a: KitchenAction) -> None:
            seen = self.visible_objects(typ)
            miss = self.layout.noise.perception_miss
            seen = [n for n in seen if self._perc_rng.random() >= miss]
            if not seen:
                a.fail(FailureClass.OBJECT_NOT_VISIBLE, f"no {typ} is visible from here")
            else:
                a.succeed(seen)

        return act.start_phases([(PERCEIVE_TIME, look)])

    def visible_objects(self, typ: str | None = None) -> list[str]:
        """Objects (of a type) in the camera's field of view and range and not occluded
        (a ray from the camera hits them first), nearest first. Held objects count."""
        rb = self.robot
        p = self._pose
        cands = []
        for name, bid in self._obj_ids.items():
            o = self._objects_by_name[name]
            if typ is not None and o.type != typ:
                continue
            if name in self._grasp:
                cands.append((0.0, name, bid))
                continue
            op = self._object_pose(name)
            d = math.hypot(op.x - p.x, op.y - p.y)
            if d > rb.camera_range:
                continue
            if abs(wrap_angle(math.atan2(op.y - p.y, op.x - p.x) - p.yaw)) > rb.camera_fov / 2:
                continue
            cands.append((d, name, bid))
        if not cands:
            return []
        froms, tos, ray_names = [], [], []
        out: list[tuple[float, str]] = []
        cx, cy = _from_base(p, 0.1, 0.0)
        for d, name, bid in cands:
            if d == 0.0:
                out.append((d, name))
                continue
            op = self._object_pose(name)
            froms.append((cx, cy, CAMERA_Z))
            tos.append((op.x, op.y, op.z))
            ray_names.append((d, name, bid))
        if froms:
            for (d, name, bid), h in zip(ray_names, pb.rayTestBatch(froms, tos, physicsClientId=self._cid),
                                         strict=True):
                if h[0] == bid or h[0] < 0:
                    out.append((d, name))
        out.sort()
        return [n for _, n in out]

    def _start_wipe(self, args: Mapping[str, Any]) -> KitchenAction:
        name = args["zone"]
        zone = next((z for z in self.layout.zones if z.name == name), None)
        if zone is None:
            raise ValueError(f"unknown zone {name!r} (known: {', '.join(z.name for z in self.layout.zones)})")
        act = Timed(self, "wipe")
        p = self._pose
        x0, y0, x1, y1 = zone.rect
        dx = max(x0 - p.x, 0.0, p.x - x1)
        dy = max(y0 - p.y, 0.0, p.y - y1)
        if math.hypot(dx, dy) > WIPE_REACH:
            return act.fail(FailureClass.PLACE_UNREACHABLE, f"zone {name} is {math.hypot(dx, dy):.2f} m away")
        dur = zone.area / WIPE_RATE
        self._wiping[name] = (self.time, dur)

        def done(a: KitchenAction) -> None:
            self._wiping.pop(name, None)
            self._wet[name] = (self.time, 1.0)
            a.succeed(name)

        def cancel(a: KitchenAction) -> None:
            lvl = self._zone_wetness(name)
            self._wiping.pop(name, None)
            self._wet[name] = (self.time, lvl)

        act.cancel_cb = cancel  # type: ignore[attr-defined]
        return act.start_phases([(dur, done)])

    # ------------------------------------------------------------------ functions
    def programmed_navigation_time(self, start: Any, goal: Any) -> float:
        """The robot's programmed navigation-time prediction, from its nominal parameters:
        turn towards the goal, drive the straight line with trapezoidal speed profile,
        turn to the goal yaw. Never fitted to experience."""
        a, b = self._pose_arg(start), self._pose_arg(goal)
        rb = self.robot
        d = math.hypot(b.x - a.x, b.y - a.y)
        t = 0.0
        if d > rb.goal_tolerance:
            head = math.atan2(b.y - a.y, b.x - a.x)
            t += _trapezoid(abs(wrap_angle(head - a.yaw)), rb.max_turn_rate, rb.turn_accel)
            t += _trapezoid(d, rb.max_speed, rb.max_accel)
            t += _trapezoid(abs(wrap_angle(b.yaw - head)), rb.max_turn_rate, rb.turn_accel)
        else:
            t += _trapezoid(abs(wrap_angle(b.yaw - a.yaw)), rb.max_turn_rate, rb.turn_accel)
        return t

    def _pose_arg(self, v: Any) -> Pose:
        """A pose-like value or a place name, as a Pose."""
        if isinstance(v, str) and v in self.layout.places:
            return self.layout.places[v]
        return as_pose(v)

    def random_free_pose(self) -> Pose:
        """A uniformly random pose where the robot fits (seeded from the world's RNG)."""
        rng = self._fn_rng
        W, D = self.layout.room.width, self.layout.room.depth
        for _ in range(10000):
            x, y = rng.uniform(0.0, W), rng.uniform(0.0, D)
            if self.grid.is_free(x, y):
                return Pose(x, y, 0.0, rng.uniform(-math.pi, math.pi))
        raise EvaluationError("no free pose found")

    def random_free_pose_in(self, x_range: Any = None, y_range: Any = None) -> Pose:
        """A random free pose with x in ``x_range`` and y in ``y_range`` ([lo, hi] or None
        for the whole room), seeded from the world's RNG."""
        rng = self._fn_rng
        W, D = self.layout.room.width, self.layout.room.depth
        x0, x1 = (0.0, W) if x_range is None else (float(x_range[0]), float(x_range[1]))
        y0, y1 = (0.0, D) if y_range is None else (float(y_range[0]), float(y_range[1]))
        for _ in range(10000):
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if self.grid.is_free(x, y):
                return Pose(x, y, 0.0, rng.uniform(-math.pi, math.pi))
        raise EvaluationError(f"no free pose in x {[x0, x1]}, y {[y0, y1]}")

    def grid_free_poses(self, step: Any, yaw: Any = 0.0) -> list[Pose]:
        """Free poses on a grid with ``step`` metres spacing covering the room."""
        st = float(step)
        if st < 0.1:
            raise EvaluationError("grid_free_poses(step) needs step >= 0.1 m")
        W, D = self.layout.room.width, self.layout.room.depth
        out = []
        nx, ny = int(W / st), int(D / st)
        ox, oy = (W - (nx - 1) * st) / 2, (D - (ny - 1) * st) / 2
        for i in range(nx):
            for j in range(ny):
                x, y = ox + i * st, oy + j * st
                if self.grid.is_free(x, y):
                    out.append(Pose(x, y, 0.0, float(yaw)))
        return out

    def _make_functions(self) -> dict[str, Function]:
        L = self.layout
        places = L.places
        zones = {z.name: z for z in L.zones}
        furn = {f.name: f for f in L.furniture}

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
            x, y = _from_base(f.pose, float(dx), float(dy))
            return Pose(x, y, 0.0, f.pose.yaw)

        def place_offset(name: Any, forward: Any, left: Any = 0.0) -> Pose:
            p = place_pose(name)
            x, y = _from_base(p, float(forward), float(left))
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
            if isinstance(lits[0], str) and lits[0] not in self._objects_by_name:
                return f"unknown object {lits[0]!r}"
            return None

        F = Function
        return {
            "place_pose": F(place_pose, 1, 1, check=check_place, doc="pose where the robot stands at a place"),
            "is_place": F(is_place, 1, 1, doc="whether a value names a place"),
            "place_names": F(lambda: sorted(places), 0, 0, doc="all place names"),
            "object_pose": F(lambda n: self._object_pose(self._obj(n).name), 1, 1, check=check_obj,
                             doc="current pose of an object"),
            "object_mass": F(lambda n: self._obj(n).mass, 1, 1, check=check_obj, doc="mass of an object in kg"),
            "object_type": F(lambda n: self._obj(n).type, 1, 1, check=check_obj, doc="type of an object"),
            "object_location": F(lambda n: self._obj(n).on, 1, 1, check=check_obj,
                                 doc="furniture an object initially stands on"),
            "objects_of_type": F(lambda t: sorted(o.name for o in L.objects if o.type == t), 1, 1,
                                 doc="names of the objects of a type"),
            "surface_pose": F(surface_pose, 1, 3, doc="surface_pose(furniture, dx, dy): point on its top"),
            "place_offset": F(place_offset, 2, 3, check=check_place,
                              doc="place_offset(place, forward, left): a point relative to a place's pose"),
            "zone_pose": F(zone_pose, 1, 1, doc="centre of a floor zone"),
            "zone_names": F(lambda: [z.name for z in L.zones], 0, 0, doc="floor zone names"),
            "zone_wetness": F(lambda n: self._zone_wetness(n), 1, 1, doc="wetness 0..1 of a floor zone"),
            "random_free_pose": F(self.random_free_pose, 0, 0, doc="seeded random pose where the robot fits"),
            "random_free_pose_in": F(self.random_free_pose_in, 2, 2,
                                     doc="random_free_pose_in(x_range, y_range): seeded random free pose"),
            "grid_free_poses": F(self.grid_free_poses, 1, 2, doc="grid_free_poses(step, yaw=0): free poses on a grid"),
            "is_free_pose": F(lambda q: self.grid.is_free(as_pose(q).x, as_pose(q).y), 1, 1,
                              doc="whether the robot fits at a pose"),
            "programmed_navigation_time": F(self.programmed_navigation_time, 2, 2,
                                            doc="programmed navigation-time prediction (s)"),
        }


def _trapezoid(d: float, vmax: float, amax: float) -> float:
    """Time to cover ``d`` from rest to rest with speed limit ``vmax`` and acceleration ``amax``."""
    if d <= 0:
        return 0.0
    if d >= vmax * vmax / amax:
        return d / vmax + vmax / amax
    return 2.0 * math.sqrt(d / amax)


class _PersonState:
    """The person's schedule and its simple walking controller (velocity commands)."""

    ACCEL = 1.0
    PATIENCE = 5.0

    def __init__(self, world: KitchenWorld, rng: random.Random) -> None:
        self.w = world
        self.rng = rng
        self.spec = world.layout.person
        self.v = (0.0, 0.0)
        self.route: list[Pose] = []
        self.mode = "outside"
        self.waited = 0.0
        if self.spec is None or world._person < 0:
            self.mode = "none"
            return
        self.t_next = rng.uniform(*self.spec.absent)

    def control(self) -> None:
        if self.mode == "none":
            return
        w, sp = self.w, self.spec
        assert sp is not None
        t = w.time
        if self.mode == "outside" and t >= self.t_next:
            spot = sp.spots[self.rng.randrange(len(sp.spots))]
            self.route = [sp.door, spot]
            self.mode = "entering"
        elif self.mode == "staying" and t >= self.t_next:
            self.route = [sp.door, sp.outside]
            self.mode = "leaving"
        vx, vy = 0.0, 0.0
        pp = w._person_pose()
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
                rp = w._pose
                rx, ry = rp.x - pp.x, rp.y - pp.y
                rd = math.hypot(rx, ry)
                near = sp.radius + w.robot_radius + 0.35
                if rd < near and (rx * ux + ry * uy) > 0:
                    self.waited += w.dt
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
        dv = self.ACCEL * w.dt
        vx = ox + max(min(vx - ox, dv), -dv)
        vy = oy + max(min(vy - oy, dv), -dv)
        self.v = (vx, vy)
        pb.resetBaseVelocity(w._person, (vx, vy, 0.0), (0.0, 0.0, 0.0), physicsClientId=w._cid)
