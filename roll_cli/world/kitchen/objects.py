"""The kitchen's movable objects: their specs, their poses in the simulation, what the
camera sees, and the height of the surface under a floor point."""

from __future__ import annotations

import math
from collections.abc import Container
from typing import Any

from roll_cli.core.errors import EvaluationError
from roll_cli.core.geometry import Pose, wrap_angle
from roll_cli.world.kitchen._pybullet import import_pybullet
from roll_cli.world.kitchen.frames import CAMERA_Z, from_base, yaw_of
from roll_cli.world.kitchen.layout import Layout, ObjectSpec
from roll_cli.world.kitchen.scene import Scene

pb = import_pybullet()


class Objects:
    """The objects of a scene.

    Args:
        layout: The world layout.
        scene: The scene whose bodies they are (its ``obj_ids`` change on each reset).

    Attributes:
        by_name: The object specs by name.
    """

    def __init__(self, layout: Layout, scene: Scene) -> None:
        self.layout = layout
        self.scene = scene
        self.by_name: dict[str, ObjectSpec] = {o.name: o for o in layout.objects}

    def pose(self, name: str) -> Pose:
        """Current pose of object ``name`` (a known name)."""
        pos, orn = pb.getBasePositionAndOrientation(self.scene.obj_ids[name], physicsClientId=self.scene.cid)
        return Pose(pos[0], pos[1], pos[2], yaw_of(orn))

    def spec(self, name: Any) -> ObjectSpec:
        """The spec of object ``name``.

        Raises:
            EvaluationError: No object has that name.
        """
        if not isinstance(name, str) or name not in self.by_name:
            raise EvaluationError(f"unknown object {name!r} (known: {', '.join(sorted(self.by_name))})")
        return self.by_name[name]

    def surface_height(self, x: float, y: float) -> float:
        """Height of the surface at floor point (x, y): a furniture top or the floor."""
        h = 0.0
        for f in self.layout.furniture:
            if f.contains_xy(x, y):
                h = max(h, f.top)
        return h

    def visible(self, p: Pose, camera_range: float, camera_fov: float, held: Container[str],
                typ: str | None = None) -> list[str]:
        """Objects (of a type) in the field of view and range of a camera on a robot at
        ``p`` and not occluded (a ray from the camera hits them first), nearest first.
        ``held`` objects count, at distance 0."""
        cands = []
        for name, bid in self.scene.obj_ids.items():
            o = self.by_name[name]
            if typ is not None and o.type != typ:
                continue
            if name in held:
                cands.append((0.0, name, bid))
                continue
            op = self.pose(name)
            d = math.hypot(op.x - p.x, op.y - p.y)
            if d > camera_range:
                continue
            if abs(wrap_angle(math.atan2(op.y - p.y, op.x - p.x) - p.yaw)) > camera_fov / 2:
                continue
            cands.append((d, name, bid))
        if not cands:
            return []
        froms, tos, ray_names = [], [], []
        out: list[tuple[float, str]] = []
        cx, cy = from_base(p, 0.1, 0.0)
        for d, name, bid in cands:
            if d == 0.0:
                out.append((d, name))
                continue
            op = self.pose(name)
            froms.append((cx, cy, CAMERA_Z))
            tos.append((op.x, op.y, op.z))
            ray_names.append((d, name, bid))
        if froms:
            for (d, name, bid), h in zip(ray_names, pb.rayTestBatch(froms, tos, physicsClientId=self.scene.cid),
                                         strict=True):
                if h[0] == bid or h[0] < 0:
                    out.append((d, name))
        out.sort()
        return [n for _, n in out]
