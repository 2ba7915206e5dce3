"""World layouts: YAML -> JSON Schema -> frozen dataclasses (no pybullet here)."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roll_cli.core.errors import SpecError
from roll_cli.core.geometry import Pose
from roll_cli.data import default_world, find, find_world, is_name, shipped_dir
from roll_cli.data import names as shipped_names
from roll_cli.spec.files import Scope, quote, read_bytes, reference, scope_of
from roll_cli.spec.loader import line_of, load_yaml
from roll_cli.spec.schemas import validate

#: The default world file: the kitchen shipped with roll (package data).
DEFAULT_WORLD = default_world()


@dataclass(frozen=True, slots=True)
class Door:
    """A gap in one wall."""

    wall: str
    center: float
    width: float


@dataclass(frozen=True, slots=True)
class Room:
    """The rectangular room [0, w] x [0, h] with walls outside it."""

    width: float
    depth: float
    wall_thickness: float = 0.1
    wall_height: float = 1.2
    floor_friction: float = 0.6
    door: Door | None = None


@dataclass(frozen=True, slots=True)
class Physics:
    """Simulation parameters."""

    time_step: float = 1.0 / 60.0
    control_dt: float = 0.1
    solver_iterations: int = 10
    grid_resolution: float = 0.05


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """The robot's description: URDF plus nominal drive, arm and sensor parameters."""

    urdf: Path
    start: Pose
    max_speed: float = 0.6
    max_accel: float = 0.5
    max_turn_rate: float = 1.2
    turn_accel: float = 2.0
    drive_force: float = 50.0
    traction: float = 0.12
    carry_speed_factor: float = 0.25
    clearance: float = 0.04
    slow_distance: float = 0.5
    goal_tolerance: float = 0.04
    yaw_tolerance: float = 0.04
    reach: float = 0.75
    approach_tolerance: float = 0.7
    arm_speed: float = 0.4
    arm_base_time: float = 1.0
    max_single_hand_mass: float = 2.0
    camera_fov: float = 1.6
    camera_range: float = 4.0
    laser_rays: int = 9
    laser_range: float = 4.0


@dataclass(frozen=True, slots=True)
class Furniture:
    """A fixed piece of furniture: a box (size = x, y, z extents) or a cylinder
    (size = diameter, diameter, height), standing on the floor."""

    name: str
    kind: str
    shape: str
    size: tuple[float, float, float]
    pose: Pose
    color: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)

    @property
    def top(self) -> float:
        """Height of the top surface."""
        return self.size[2]

    def contains_xy(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether the floor point (x, y) lies under this furniture (grown by ``margin``)."""
        dx, dy = x - self.pose.x, y - self.pose.y
        if self.shape == "cylinder":
            return math.hypot(dx, dy) <= self.size[0] / 2 + margin
        c, s = math.cos(-self.pose.yaw), math.sin(-self.pose.yaw)
        lx, ly = c * dx - s * dy, s * dx + c * dy
        return abs(lx) <= self.size[0] / 2 + margin and abs(ly) <= self.size[1] / 2 + margin


@dataclass(frozen=True, slots=True)
class ObjectSpec:
    """A movable object standing on a piece of furniture at an offset (furniture frame)."""

    name: str
    type: str
    shape: str
    mass: float
    size: tuple[float, float, float]
    on: str
    offset: tuple[float, float] = (0.0, 0.0)
    color: tuple[float, float, float, float] = (0.2, 0.4, 0.9, 1.0)


@dataclass(frozen=True, slots=True)
class Zone:
    """A floor zone [x0, x1] x [y0, y1] with its own friction; wiping makes it wet."""

    name: str
    rect: tuple[float, float, float, float]
    friction: float = 0.6
    drying_time: float = 60.0

    def contains(self, x: float, y: float) -> bool:
        """Whether (x, y) is in the zone."""
        x0, y0, x1, y1 = self.rect
        return x0 <= x <= x1 and y0 <= y <= y1

    @property
    def center(self) -> tuple[float, float]:
        """Centre of the zone."""
        x0, y0, x1, y1 = self.rect
        return (x0 + x1) / 2, (y0 + y1) / 2

    @property
    def area(self) -> float:
        """Area in m^2."""
        x0, y0, x1, y1 = self.rect
        return (x1 - x0) * (y1 - y0)


@dataclass(frozen=True, slots=True)
class PersonSpec:
    """The simulated person: walks from outside through the door to a spot and back."""

    outside: Pose
    door: Pose
    spots: tuple[Pose, ...]
    radius: float = 0.25
    speed: float = 1.1
    absent: tuple[float, float] = (25.0, 70.0)
    present: tuple[float, float] = (6.0, 18.0)
    enabled: bool = True


@dataclass(frozen=True, slots=True)
class Noise:
    """Seeded variation between runs."""

    placement: float = 0.015
    actuation: float = 0.03
    perception_miss: float = 0.05
    wet_slip: float = 0.15


@dataclass(frozen=True, slots=True)
class Layout:
    """A whole world layout."""

    name: str
    file: str
    room: Room
    physics: Physics
    robot: RobotSpec
    furniture: tuple[Furniture, ...]
    places: dict[str, Pose]
    objects: tuple[ObjectSpec, ...] = ()
    zones: tuple[Zone, ...] = ()
    person: PersonSpec | None = None
    noise: Noise = field(default_factory=Noise)

    def furniture_named(self, name: str) -> Furniture:
        """The furniture called ``name``."""
        for f in self.furniture:
            if f.name == name:
                return f
        raise KeyError(name)


def _pose(d: Any) -> Pose:
    return Pose(float(d["x"]), float(d["y"]), float(d.get("z", 0.0)), float(d.get("yaw", 0.0)))


def _pick(d: Any, keys: tuple[str, ...]) -> dict[str, Any]:
    return {k: d[k] for k in keys if k in d}


def resolve_world_path(path: str | Path | None) -> Path:
    """Find a world file: ``None`` is the shipped kitchen (:data:`DEFAULT_WORLD`); a name
    (no ``/``, no suffix) is the shipped world with that file stem (``kitchen_small``) or
    that ``world.name`` (``kitchen-small``); anything else is a path to the user's file
    (relative to the working directory, as typed).

    Raises:
        SpecError: a name that no shipped world has.
    """
    if path is None:
        return DEFAULT_WORLD
    text = str(path)
    if not is_name(text):
        return Path(path)
    if text == "toy":
        raise SpecError("--world toy is the kinematic toy world, which has no layout file")
    found = find_world(text)
    if found is None:  # the name a layout gives itself (world.name), which runs record
        by_name = find_world_files(text)
        found = by_name[0] if len(by_name) == 1 else None
    if found is None:
        raise SpecError(f"--world {quote(text)}: no world of that name ships with roll (shipped: "
                        f"{', '.join(shipped_names('worlds'))}, and toy); give a path to a world file, e.g. ./{text}.yaml")
    return found


def _world_path(path: str | Path | None) -> tuple[Path, Path | None]:
    """The world file (see :func:`resolve_world_path`) and the directory a relative path
    was found under when that is not the working directory (never, now: kept for callers)."""
    return resolve_world_path(path), None


def robot_path(urdf: str, world_file: Path) -> Path | None:
    """The robot description a layout's ``robot.urdf`` names: a name (``b21``) is the
    robot shipped with roll (``None`` if none has that name); a relative path is relative
    to the layout file's directory; an absolute path is itself."""
    if is_name(urdf):
        return find("robots", urdf)
    u = Path(urdf)
    return u if u.is_absolute() else world_file.parent / u


#: The largest robot description (URDF) read (bytes).
MAX_URDF_BYTES = 4 * 1024 * 1024


def check_urdf(urdf: Path, *, world_file: str) -> None:
    """Parse a robot description as XML (without pybullet): a ``<robot>`` root with a
    ``<link>``. The messages name the URDF and its line, never its content.

    Raises:
        SpecError: not a regular file, too large, not well-formed XML, not a URDF.
    """
    import xml.etree.ElementTree as ET
    from xml.parsers import expat

    data = read_bytes(urdf, limit=MAX_URDF_BYTES, what="robot description")
    where = f"(robot.urdf of world {world_file})"
    try:
        root = ET.fromstring(data)  # noqa: S314 - expat >= 2.4 bounds entity expansion; no external entities
    except ET.ParseError as exc:
        line, _col = getattr(exc, "position", (None, None))
        problem = expat.errors.messages.get(getattr(exc, "code", -1), "syntax error")
        raise SpecError(f"robot description is not well-formed XML ({problem}) {where}", file=str(urdf),
                        line=line) from None
    if root.tag != "robot":
        raise SpecError(f"robot description is not a URDF: its root element is not <robot> {where}", file=str(urdf),
                        line=1)
    if root.find("link") is None:
        raise SpecError(f"robot description is not a valid URDF: it has no <link> element {where}",
                        file=str(urdf), line=1)


#: Where :func:`find_world_files` looks for layouts by name: the worlds shipped with roll.
WORLDS_DIR = shipped_dir("worlds")


def find_world_files(name: str) -> list[Path]:
    """The shipped layout files (:data:`WORLDS_DIR`) whose ``world.name`` is ``name``.

    Runs record their world by this name only (``runs.world``), so this is how a stored
    run's world is found again; a run in a world of the user's own is drawn with its file
    given (``--world FILE``). Files that do not parse are skipped (they cannot be the
    world a run used).
    """
    out: list[Path] = []
    for f in sorted(WORLDS_DIR.glob("*.y*ml")):
        try:
            doc = load_yaml(f)
        except SpecError:
            continue
        w = doc.get("world") if isinstance(doc, dict) else None
        if isinstance(w, dict) and w.get("name") == name:
            out.append(f)
    return out


def _reject_non_finite(doc: Any, file: str) -> None:
    """A world is physical: ``.nan`` and ``.inf`` (which YAML reads as floats, and JSON
    Schema's ``number`` accepts) are refused wherever they appear, with the line.

    Raises:
        SpecError: the first non-finite number.
    """
    import math

    stack: list[tuple[Any, list[Any]]] = [(doc, [])]
    while stack:
        node, where = stack.pop()
        if isinstance(node, float) and not math.isfinite(node):
            shown = "/".join(str(k) for k in where)
            raise SpecError(f"{shown} is {node}; a world's numbers must be finite", file=file,
                            line=line_of(doc, where))
        if isinstance(node, dict):
            stack.extend((v, [*where, k]) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, [*where, i]) for i, v in enumerate(node))


def load_layout(path: str | Path | None = None) -> Layout:
    """Load, validate and cross-check a world layout file.

    Raises:
        SpecError: malformed YAML, schema violations, unknown or duplicate names, objects
            on unknown furniture, places inside furniture, missing robot description.
    """
    p, base = _world_path(path)
    file = str(p)
    scope: Scope = scope_of(p, base=base)
    doc = load_yaml(p)
    validate(doc, "world", file)
    _reject_non_finite(doc, file)
    w = doc["world"]

    def err(msg: str, where: list[Any]) -> SpecError:
        return SpecError(msg, file=file, line=line_of(doc, ["world", *where]))

    r = w["room"]
    door = None
    if "door" in r:
        dd = r["door"]
        door = Door(dd["wall"], float(dd["center"]), float(dd["width"]))
    room = Room(float(r["size"][0]), float(r["size"][1]), door=door,
                **{k: float(v) for k, v in _pick(r, ("wall_thickness", "wall_height", "floor_friction")).items()})
    physics = Physics(**_pick(w.get("physics", {}), ("time_step", "control_dt", "solver_iterations",
                                                     "grid_resolution")))
    if physics.control_dt < physics.time_step:
        raise err("physics.control_dt must be at least physics.time_step", ["physics", "control_dt"])

    rb = w["robot"]
    uline = line_of(doc, ["world", "robot", "urdf"])
    urdf = robot_path(str(rb["urdf"]), p)
    if urdf is None:
        raise err(f"robot description {quote(rb['urdf'])}: no robot of that name ships with roll (shipped: "
                  f"{', '.join(shipped_names('robots'))}); give a path to a URDF file", ["robot", "urdf"])
    if not (urdf.exists() or urdf.is_symlink()):
        raise err(f"robot description {quote(rb['urdf'])} not found (looked for {urdf})", ["robot", "urdf"])
    urdf = reference(urdf, scope, relative_to=Path.cwd(), what="robot description", file=file, line=uline,
                     suffixes=None)
    check_urdf(urdf, world_file=file)
    params = {k: v for k, v in rb.items() if k not in ("urdf", "start")}
    robot = RobotSpec(urdf=urdf, start=_pose(rb["start"]), **params)

    names: dict[str, list[Any]] = {}
    furniture = []
    for i, f in enumerate(w["furniture"]):
        if f["name"] in names:
            raise err(f"duplicate name {f['name']!r}", ["furniture", i, "name"])
        names[f["name"]] = ["furniture", i]
        size = tuple(float(v) for v in f["size"])
        if f["shape"] == "cylinder":
            size = (size[0], size[0], size[2])
        furniture.append(Furniture(f["name"], f.get("kind", f["name"]), f["shape"], size,  # type: ignore[arg-type]
                                   _pose(f["pose"]), tuple(f.get("color", (0.6, 0.6, 0.6, 1.0)))))  # type: ignore[arg-type]
    fur_by_name = {f.name: f for f in furniture}

    objects = []
    for i, o in enumerate(w.get("objects", [])):
        if o["name"] in names:
            raise err(f"duplicate name {o['name']!r}", ["objects", i, "name"])
        names[o["name"]] = ["objects", i]
        if o["at"] not in fur_by_name:
            raise err(f"object {o['name']!r} is on unknown furniture {o['at']!r} "
                      f"(known: {', '.join(sorted(fur_by_name))})", ["objects", i, "at"])
        fur = fur_by_name[o["at"]]
        off = tuple(float(v) for v in o.get("offset", (0.0, 0.0)))
        size = tuple(float(v) for v in o["size"])
        if abs(off[0]) > fur.size[0] / 2 or abs(off[1]) > fur.size[1] / 2:
            raise err(f"object {o['name']!r} offset {list(off)} is off the top of {fur.name!r}",
                      ["objects", i, "offset"])
        objects.append(ObjectSpec(o["name"], o["type"], o.get("shape", "box"), float(o["mass"]),
                                  size, o["at"], off,  # type: ignore[arg-type]
                                  tuple(o.get("color", (0.2, 0.4, 0.9, 1.0)))))  # type: ignore[arg-type]

    places: dict[str, Pose] = {}
    for name, pd in w["places"].items():
        pose = _pose(pd)
        if not (0.0 < pose.x < room.width and 0.0 < pose.y < room.depth):
            raise err(f"place {name!r} is outside the room", ["places", name])
        for f in furniture:
            if f.contains_xy(pose.x, pose.y, 0.0):
                raise err(f"place {name!r} is inside furniture {f.name!r}", ["places", name])
        places[name] = pose

    zones = []
    for i, z in enumerate(w.get("zones", [])):
        if z["name"] in names or z["name"] in places:
            raise err(f"duplicate name {z['name']!r}", ["zones", i, "name"])
        names[z["name"]] = ["zones", i]
        x0, y0, x1, y1 = (float(v) for v in z["rect"])
        if x1 <= x0 or y1 <= y0:
            raise err("zone rect must be [x0, y0, x1, y1] with x1 > x0 and y1 > y0", ["zones", i, "rect"])
        zones.append(Zone(z["name"], (x0, y0, x1, y1), float(z.get("friction", room.floor_friction)),
                          float(z.get("drying_time", 60.0))))

    person = None
    if "person" in w:
        pd = w["person"]
        person = PersonSpec(_pose(pd["outside"]), _pose(pd["door"]), tuple(_pose(s) for s in pd["spots"]),
                            **{k: (tuple(v) if isinstance(v, list) else v)
                               for k, v in _pick(pd, ("radius", "speed", "absent", "present", "enabled")).items()})
        for key in ("absent", "present"):
            lo, hi = getattr(person, key)
            if hi < lo:
                raise err(f"person.{key} must be [min, max] with min <= max", ["person", key])
    nd = w.get("noise", {})
    if "perception_pose" in nd:  # deprecated: accepted so that older layout files still load
        warnings.warn(f"{file}:{line_of(doc, ['world', 'noise', 'perception_pose'])}: noise.perception_pose is "
                      "deprecated and ignored (the world never used it); delete it", FutureWarning, stacklevel=2)
    noise = Noise(**_pick(nd, ("placement", "actuation", "perception_miss", "wet_slip")))
    return Layout(w["name"], file, room, physics, robot, tuple(furniture), places, tuple(objects),
                  tuple(zones), person, noise)
