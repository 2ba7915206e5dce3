"""The kitchen's scene builder: floor, walls, furniture, objects, the robot and the person.

:class:`Scene` owns the pybullet body ids; :meth:`Scene.build` resets the simulation and
builds everything but the objects, :meth:`Scene.spawn_objects` places those with their
placement noise. The robot description is loaded here and checked (why pybullet refused a
URDF, the base's footprint radius from its collision geometry).
"""

from __future__ import annotations

import math
import random
from typing import Any

from roll_cli.world.base import WorldError
from roll_cli.world.kitchen._pybullet import import_pybullet
from roll_cli.world.kitchen.frames import BASE_Z, G, quat
from roll_cli.world.kitchen.layout import Layout

pb = import_pybullet()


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


class Scene:
    """The pybullet bodies of one kitchen.

    Args:
        layout: The world layout.
        cid: The pybullet client.

    Attributes:
        robot_radius: Circumscribed radius of the base's collision geometry in the floor
            plane (from the URDF; read on the first :meth:`build`).
        robot_mass: Mass of the robot's base link (kg).
        robot: Body id of the robot.
        person: Body id of the person, -1 without one.
        obj_ids: Body id of each object by name; ``obj_names`` the other way round.
        wall_segments: (x0, y0, x1, y1) of each wall box.
    """

    def __init__(self, layout: Layout, cid: int) -> None:
        self.layout = layout
        self.cid = cid
        self.robot_radius = 0.0
        self.robot_mass = 0.0
        self.floor = -1
        self.robot = -1
        self.person = -1
        self.static: dict[str, int] = {}
        self.walls: list[int] = []
        self.wall_segments: list[tuple[float, float, float, float]] = []
        self.obj_ids: dict[str, int] = {}
        self.obj_names: dict[int, str] = {}

    def build(self) -> None:
        """Reset the simulation and build the room, the furniture, the robot and the person
        (the robot's geometry is read from its URDF on the first build)."""
        cid = self.cid
        L = self.layout
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0, 0, -G, physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=L.physics.time_step, numSolverIterations=L.physics.solver_iterations,
                                     deterministicOverlappingPairs=1, physicsClientId=cid)
        pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=cid)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
        self.floor = pb.createMultiBody(0, plane, physicsClientId=cid)
        pb.changeDynamics(self.floor, -1, lateralFriction=L.room.floor_friction, physicsClientId=cid)
        self.static = {}
        self._build_walls()
        for f in L.furniture:
            col, vis = _shapes(f.shape, f.size, f.color, cid)
            self.static[f.name] = pb.createMultiBody(0, col, vis, [f.pose.x, f.pose.y, f.size[2] / 2],
                                                      quat(f.pose.yaw), physicsClientId=cid)
        s = L.robot.start
        self.robot = _load_robot(L, [s.x, s.y, BASE_Z], quat(s.yaw), cid)
        if not self.robot_radius:  # the first build: read the robot's geometry
            self.robot_radius = _base_radius(self.robot, str(L.robot.urdf), cid)
            self.robot_mass = float(pb.getDynamicsInfo(self.robot, -1, physicsClientId=cid)[0])
        pb.changeDynamics(self.robot, -1, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0,
                          linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                          activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=cid)
        self.person = -1
        if L.person is not None and L.person.enabled:
            r = L.person.radius
            col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=1.7, physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=1.7, rgbaColor=(0.9, 0.7, 0.5, 1),
                                       physicsClientId=cid)
            o = L.person.outside
            self.person = pb.createMultiBody(70.0, col, vis, [o.x, o.y, 0.85], physicsClientId=cid)
            pb.changeDynamics(self.person, -1, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0,
                              linearDamping=0.0, angularDamping=0.0, restitution=0.0,
                              activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=cid)

    def _build_walls(self) -> None:
        """The four walls, with the door cut out."""
        cid = self.cid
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
        self.walls = []
        for x0, y0, x1, y1 in segs:
            if x1 - x0 <= 1e-6 or y1 - y0 <= 1e-6:
                continue
            half = [(x1 - x0) / 2, (y1 - y0) / 2, h / 2]
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=(0.85, 0.85, 0.8, 1),
                                       physicsClientId=cid)
            self.walls.append(pb.createMultiBody(0, col, vis, [(x0 + x1) / 2, (y0 + y1) / 2, h / 2],
                                                  physicsClientId=cid))
        self.wall_segments = [s for s in segs if s[2] - s[0] > 1e-6 and s[3] - s[1] > 1e-6]

    def spawn_objects(self, rng: random.Random) -> None:
        """Place the objects on their furniture, with the placement noise drawn from ``rng``."""
        cid = self.cid
        L = self.layout
        sigma = L.noise.placement
        self.obj_ids = {}
        self.obj_names = {}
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
            bid = pb.createMultiBody(o.mass, col, vis, [x, y, z], quat(fur.pose.yaw + dyaw), physicsClientId=cid)
            pb.changeDynamics(bid, -1, lateralFriction=0.8, activationState=pb.ACTIVATION_STATE_SLEEP,
                              physicsClientId=cid)
            self.obj_ids[o.name] = bid
            self.obj_names[bid] = o.name
