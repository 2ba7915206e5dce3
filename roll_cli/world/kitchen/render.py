"""Top-down maps of a kitchen and of the toy world (matplotlib, Agg backend, imported
lazily).

A map shows a run in one of two ways, never mixed up: the *driven path* (the
``robot-path`` trace, the robot's pose sampled while it drove) as a line, or, for a run
without a trace, the *navigation end poses* as markers with no line between them (the
robot did not drive in straight lines between them: it went around the furniture). The
legend says which is which.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.world.kitchen.layout import Furniture, Layout, load_layout

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from roll_cli.world.toy import ToyWorld

Points = Sequence[tuple[float, float]]

#: Legend labels of what a map shows of a run.
DRIVEN_LABEL = "driven path (robot-path trace)"
ENDS_LABEL = "navigation end poses (no trace: not the path driven)"
OBJECTS_LABEL = "objects"
PLACES_LABEL = "places"
START_LABEL = "robot start"


def object_position(furniture: Furniture, offset: tuple[float, float]) -> tuple[float, float]:
    """Where the simulation puts an object standing on ``furniture`` at ``offset`` (in
    the furniture's frame) before placement noise: the offset kept on the top (2 cm from
    its edge), rotated by the furniture's yaw -- as
    :meth:`roll_cli.world.kitchen.world.KitchenWorld` spawns it."""
    w, d = furniture.size[0], furniture.size[1]
    dx = max(min(offset[0], w / 2 - 0.02), -w / 2 + 0.02)
    dy = max(min(offset[1], d / 2 - 0.02), -d / 2 + 0.02)
    c, s = math.cos(furniture.pose.yaw), math.sin(furniture.pose.yaw)
    return furniture.pose.x + c * dx - s * dy, furniture.pose.y + s * dx + c * dy


def object_positions(layout: Layout) -> dict[str, tuple[float, float]]:
    """The (x, y) of every object of a layout as the simulation places it (noise-free)."""
    return {o.name: object_position(layout.furniture_named(o.on), o.offset) for o in layout.objects}


def draw_map(world_or_layout: Any, *, path_xy: Points | None = None, end_poses: Points | None = None) -> Figure:
    """Draw walls, furniture, places, objects, floor zones and a run's driven path or
    navigation end poses.

    Args:
        world_or_layout: A :class:`~roll_cli.world.kitchen.world.KitchenWorld` (objects and
            robot drawn where they are now), a :class:`Layout`, or a layout file path.
        path_xy: The driven path as (x, y) points: a line.
        end_poses: Navigation end poses of a run without a trace: markers, no line.

    Returns:
        The matplotlib figure (not saved).
    """
    from matplotlib import patches

    world = None
    if isinstance(world_or_layout, Layout):
        layout = world_or_layout
    elif isinstance(world_or_layout, str | Path):
        layout = load_layout(world_or_layout)
    else:
        world = world_or_layout
        layout = world.layout
    room = layout.room
    fig, ax = _figure(2 + room.width * 1.3, 1.5 + room.depth * 1.3)
    t = room.wall_thickness
    segs = world.wall_segments if world is not None else _wall_segments(layout)
    for x0, y0, x1, y1 in segs:
        ax.add_patch(patches.Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.3"))
    for z in layout.zones:
        x0, y0, x1, y1 = z.rect
        wet = world.functions()["zone_wetness"].fn(z.name) if world is not None else 0.0
        ax.add_patch(patches.Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=(0.3, 0.5, 1.0, 0.1 + 0.4 * wet),
                                       edgecolor=(0.3, 0.5, 1.0, 0.6), linestyle="--"))
        ax.text(x0 + 0.05, y0 + 0.05, f"{z.name} (mu {z.friction:g})", fontsize=6, color="navy")
    for f in layout.furniture:
        color = f.color[:3]
        if f.shape == "cylinder":
            ax.add_patch(patches.Circle((f.pose.x, f.pose.y), f.size[0] / 2, facecolor=color, edgecolor="k"))
        else:
            w, d = f.size[0], f.size[1]
            c, s = math.cos(f.pose.yaw), math.sin(f.pose.yaw)
            corner = (f.pose.x - c * w / 2 + s * d / 2, f.pose.y - s * w / 2 - c * d / 2)
            ax.add_patch(patches.Rectangle(corner, w, d, angle=math.degrees(f.pose.yaw), facecolor=color,
                                           edgecolor="k"))
        ax.text(f.pose.x, f.pose.y, f.name, fontsize=7, ha="center", va="center",
                color="w" if sum(color) < 1.2 else "k")
    _places(ax, layout.places)
    if world is not None:
        objs = [(p.x, p.y) for p in world.fluent("objects").values()]
        _objects(ax, objs)
        r = world.fluent("robot")
        ax.add_patch(patches.Circle((r.x, r.y), world.robot_radius, facecolor=(0.8, 0.1, 0.1, 0.5), edgecolor="r"))
        ax.arrow(r.x, r.y, 0.3 * math.cos(r.yaw), 0.3 * math.sin(r.yaw), head_width=0.08, color="r")
        if world.fluent("person-in-kitchen"):
            pp = world.fluent("person")
            ax.add_patch(patches.Circle((pp.x, pp.y), world.person_radius, facecolor="orange", edgecolor="k"))
    else:
        _objects(ax, list(object_positions(layout).values()))
    start = layout.robot.start
    _run(ax, (start.x, start.y), path_xy, end_poses)
    ax.set_xlim(-t - 0.3, room.width + t + 0.3)
    ax.set_ylim(-t - 0.3, room.depth + t + 0.3)
    _finish(ax, layout.name)
    return fig


def render_map(world_or_layout: Any, out_png: Path, path_xy: Points | None = None, *,
               end_poses: Points | None = None) -> Path:
    """:func:`draw_map`, written to ``out_png`` (PNG). Returns ``out_png``."""
    return _save(draw_map(world_or_layout, path_xy=path_xy, end_poses=end_poses), out_png)


def draw_toy_map(world: ToyWorld, *, path_xy: Points | None = None, end_poses: Points | None = None) -> Figure:
    """The toy world from above: its places (with their headings), objects, obstacles and
    the robot's start, with a run's driven path or navigation end poses (see
    :func:`draw_map`). The toy world has no walls: the view spans everything drawn."""
    from matplotlib import patches

    start = (world.start_pose.x, world.start_pose.y)
    xs = [start[0], *(p.x for p in world.places.values()), *(p.x for p, _m in world.initial_objects.values())]
    ys = [start[1], *(p.y for p in world.places.values()), *(p.y for p, _m in world.initial_objects.values())]
    for b in world.obstacles:
        xs += [b.x_min, b.x_max]
        ys += [b.y_min, b.y_max]
    for pts in (path_xy or (), end_poses or ()):
        xs += [x for x, _ in pts]
        ys += [y for _, y in pts]
    x0, x1, y0, y1 = min(xs) - 0.6, max(xs) + 0.6, min(ys) - 0.6, max(ys) + 0.6
    fig, ax = _figure(2 + (x1 - x0) * 1.3, 1.5 + (y1 - y0) * 1.3)
    for b in world.obstacles:
        ax.add_patch(patches.Rectangle((b.x_min, b.y_min), b.x_max - b.x_min, b.y_max - b.y_min, facecolor="0.6",
                                       edgecolor="k"))
    _places(ax, world.places)
    _objects(ax, [(p.x, p.y) for p, _m in world.initial_objects.values()])
    for name, (p, _m) in world.initial_objects.items():
        ax.text(p.x + 0.05, p.y + 0.05, name, fontsize=6, color="tab:blue")
    _run(ax, start, path_xy, end_poses)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    _finish(ax, f"{world.name} (kinematic point robot, no walls)")
    return fig


def render_toy_map(world: ToyWorld, out_png: Path, path_xy: Points | None = None, *,
                   end_poses: Points | None = None) -> Path:
    """:func:`draw_toy_map`, written to ``out_png`` (PNG). Returns ``out_png``."""
    return _save(draw_toy_map(world, path_xy=path_xy, end_poses=end_poses), out_png)


def _figure(width: float, height: float) -> tuple[Figure, Axes]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    return fig, fig.add_subplot(1, 1, 1)


def _places(ax: Axes, places: Any) -> None:
    first = True
    for name, p in places.items():
        ax.plot([p.x], [p.y], "o", color="green", ms=4, label=PLACES_LABEL if first else "_nolegend_")
        first = False
        ax.arrow(p.x, p.y, 0.2 * math.cos(p.yaw), 0.2 * math.sin(p.yaw), head_width=0.06, color="green")
        ax.text(p.x + 0.05, p.y - 0.15, name, fontsize=6, color="green")


def _objects(ax: Axes, xy: Points) -> None:
    if xy:
        xs, ys = zip(*xy, strict=True)
        ax.plot(xs, ys, "s", color="tab:blue", ms=3, linestyle="none", label=OBJECTS_LABEL)


def _run(ax: Axes, start: tuple[float, float], path_xy: Points | None, end_poses: Points | None) -> None:
    """A run: its driven path as a line, or its navigation end poses as numbered markers
    with no line between them; with a legend saying which."""
    if not path_xy and not end_poses:
        return
    ax.plot([start[0]], [start[1]], "D", color="red", ms=5, linestyle="none", label=START_LABEL)
    if path_xy:
        xs, ys = zip(*path_xy, strict=True)
        ax.plot(xs, ys, "-", color="red", lw=1.2, label=DRIVEN_LABEL)
    if end_poses:
        xs, ys = zip(*end_poses, strict=True)
        ax.plot(xs, ys, "x", color="darkorange", ms=7, mew=1.5, linestyle="none", label=ENDS_LABEL)
        for i, (x, y) in enumerate(end_poses, start=1):
            ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=6, color="darkorange")
    ax.legend(loc="best", fontsize=6, framealpha=0.85)


def _finish(ax: Axes, title: str) -> None:
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _save(fig: Figure, out_png: Path) -> Path:
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def _wall_segments(layout: Layout) -> list[tuple[float, float, float, float]]:
    room = layout.room
    t, W, D = room.wall_thickness, room.width, room.depth
    walls = {"south": (-t, -t, W + t, 0.0), "north": (-t, D, W + t, D + t),
             "west": (-t, 0.0, 0.0, D), "east": (W, 0.0, W + t, D)}
    out = []
    for name, (x0, y0, x1, y1) in walls.items():
        door = room.door
        if door is not None and door.wall == name:
            a, b = door.center - door.width / 2, door.center + door.width / 2
            out += [(x0, y0, a, y1), (b, y0, x1, y1)] if name in ("south", "north") else [(x0, y0, x1, a), (x0, b, x1, y1)]
        else:
            out.append((x0, y0, x1, y1))
    return out
