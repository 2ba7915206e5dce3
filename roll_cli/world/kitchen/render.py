"""Top-down map of a kitchen (matplotlib, Agg backend, imported lazily)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from roll_cli.world.kitchen.layout import Layout, load_layout


def render_map(world_or_layout: Any, out_png: Path, path_xy: list[tuple[float, float]] | None = None) -> Path:
    """Draw walls, furniture, places, objects, floor zones and an optional driven path.

    Args:
        world_or_layout: A :class:`~roll_cli.world.kitchen.world.KitchenWorld` (objects and
            robot drawn where they are now), a :class:`Layout`, or a layout file path.
        out_png: Where to write the PNG.
        path_xy: Optional driven path as (x, y) points.

    Returns:
        ``out_png``.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib import patches
    from matplotlib.figure import Figure

    world = None
    if isinstance(world_or_layout, Layout):
        layout = world_or_layout
    elif isinstance(world_or_layout, str | Path):
        layout = load_layout(world_or_layout)
    else:
        world = world_or_layout
        layout = world.layout
    room = layout.room
    fig = Figure(figsize=(2 + room.width * 1.3, 1.5 + room.depth * 1.3), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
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
    for name, p in layout.places.items():
        ax.plot([p.x], [p.y], "o", color="green", ms=4)
        ax.arrow(p.x, p.y, 0.2 * math.cos(p.yaw), 0.2 * math.sin(p.yaw), head_width=0.06, color="green")
        ax.text(p.x + 0.05, p.y - 0.15, name, fontsize=6, color="green")
    if world is not None:
        for p in world.fluent("objects").values():
            ax.plot([p.x], [p.y], "s", color="tab:blue", ms=3)
        r = world.fluent("robot")
        ax.add_patch(patches.Circle((r.x, r.y), world.robot_radius, facecolor=(0.8, 0.1, 0.1, 0.5), edgecolor="r"))
        ax.arrow(r.x, r.y, 0.3 * math.cos(r.yaw), 0.3 * math.sin(r.yaw), head_width=0.08, color="r")
        if world.fluent("person-in-kitchen"):
            pp = world.fluent("person")
            ax.add_patch(patches.Circle((pp.x, pp.y), world.person_radius, facecolor="orange", edgecolor="k"))
    else:
        for o in layout.objects:
            f = layout.furniture_named(o.on)
            ax.plot([f.pose.x + o.offset[0]], [f.pose.y + o.offset[1]], "s", color="tab:blue", ms=3)
    if path_xy:
        xs, ys = zip(*path_xy, strict=True)
        ax.plot(xs, ys, "-", color="red", lw=1.2)
    ax.set_xlim(-t - 0.3, room.width + t + 0.3)
    ax.set_ylim(-t - 0.3, room.depth + t + 0.3)
    ax.set_aspect("equal")
    ax.set_title(f"{layout.name}")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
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
