"""The factories of roll's own worlds, registered in ``pyproject.toml`` under the
entry-point group ``roll.worlds`` exactly as a third party registers its own:

* ``kitchen``, ``kitchen_small`` and ``kitchen_l``: the pybullet kitchen, built from a layout file
  (``--world FILE``, or the shipped layout of that name);
* ``toy``: the kinematic toy world (:class:`roll_cli.world.toy.ToyWorld`), which has no
  layout file.

Nothing here imports pybullet, or the kitchen, until a world is built, drawn or checked:
loading the entry points (``roll world list``) stays cheap.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from roll_cli.core.errors import SpecError
from roll_cli.world.base import MapSource, World, WorldError, WorldInfo

#: The kitchen's fluents (``roll_cli.world.kitchen.world``), checked against the built
#: world by ``tests/world/test_conformance.py``.
KITCHEN_INFO = WorldInfo(
    fluents={"robot": "pose", "robot-velocity": "number", "timestep": "number", "held-left": "string?",
             "held-right": "string?", "carrying": "bool", "load-mass": "number", "person-in-kitchen": "bool",
             "person": "pose", "floor-wetness": "number", "objects": "mapping"},
    primitives=("navigate", "grip", "release", "perceive", "wipe"),
    doc="the pybullet kitchen, built from a layout file",
)

#: The toy world's fluents (:class:`roll_cli.world.toy.ToyWorld`).
TOY_INFO = WorldInfo(
    fluents={"robot": "pose", "time": "number", "timestep": "number", "carrying": "bool", "held-left": "string?",
             "held-right": "string?", "person-in-kitchen": "bool", "robot-velocity": "number",
             "load-mass": "number", "objects": "mapping"},
    primitives=("move", "navigate", "grip", "release", "beep", "count"),
    doc="a deterministic kinematic point robot, no pybullet",
)


class KitchenFactory:
    """Builds the pybullet kitchen from a layout: the file given, else ``default`` (a
    shipped layout's name; ``None``: the shipped kitchen).

    Args:
        default: The layout used when none is given.
        doc: One line for ``roll world list``.
    """

    def __init__(self, default: str | None, doc: str) -> None:
        self.default = default
        self.info = WorldInfo(KITCHEN_INFO.fluents, KITCHEN_INFO.primitives, doc)

    def _layout(self, layout: Path | None) -> str | Path | None:
        return self.default if layout is None else layout

    def __call__(self, layout: Path | None, *, gui: bool) -> World:
        """Build the kitchen (pybullet DIRECT, or its GUI with ``gui``).

        Raises:
            SpecError: ``gui`` without a display; the layout is wrong.
        """
        if gui and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                             or os.environ.get("WAYLAND_DISPLAY")):
            raise SpecError("--gui needs a display, and DISPLAY is not set (run without --gui, or under xvfb-run)")
        from roll_cli.world.kitchen import load_world

        return load_world(self._layout(layout), gui=gui)

    def check_file(self, path: Path) -> None:
        """Validate a layout file fully, without pybullet."""
        from roll_cli.world.kitchen import load_layout

        load_layout(path)

    def layouts_named(self, name: str) -> list[Path]:
        """The shipped layouts whose ``world.name`` is ``name`` (``kitchen-small``: what
        runs record), sorted."""
        from roll_cli.world.kitchen.layout import find_world_files

        return find_world_files(name)

    def map_of(self, layout: Path | None) -> MapSource:
        """The layout, to draw top-down."""
        from roll_cli.world.kitchen import load_layout
        from roll_cli.world.kitchen.render import render_map

        lay = load_layout(self._layout(layout))
        return MapSource(lay.file, lay.name, (lay.file,),
                         lambda out, p, e: render_map(lay, out, p, end_poses=e))


#: ``kitchen``: the shipped kitchen, or the layout file given.
kitchen = KitchenFactory(None, "the pybullet kitchen (6 x 5 m); --world FILE builds a layout of your own")
#: ``kitchen_small``: the shipped galley kitchen.
kitchen_small = KitchenFactory("kitchen_small", "the pybullet galley kitchen (4 x 3.5 m)")
#: ``kitchen_l``: the shipped L-shaped kitchen (Figure 7's second layout).
kitchen_l = KitchenFactory("kitchen_l", "the pybullet L-shaped kitchen (7 x 6 m, door east)")


class ToyFactory:
    """Builds the kinematic toy world; it has no layout file."""

    info = TOY_INFO

    def __call__(self, layout: Path | None, *, gui: bool) -> World:
        """A fresh :class:`roll_cli.world.toy.ToyWorld` (``gui`` is ignored: it has no viewer).

        Raises:
            WorldError: a layout file was given.
        """
        if layout is not None:
            raise WorldError("the toy world has no layout file")
        from roll_cli.world.toy import ToyWorld

        return ToyWorld()

    def map_of(self, layout: Path | None) -> MapSource:
        """The toy world, to draw top-down."""
        from roll_cli.world.kitchen.render import render_toy_map
        from roll_cli.world.toy import ToyWorld

        world = self(layout, gui=False)
        assert isinstance(world, ToyWorld)
        return MapSource("toy", world.name, (), lambda out, p, e: render_toy_map(world, out, p, end_poses=e))


#: ``toy``: the kinematic toy world.
toy = ToyFactory()

__all__ = ["KITCHEN_INFO", "TOY_INFO", "KitchenFactory", "ToyFactory", "kitchen", "kitchen_l", "kitchen_small", "toy"]
