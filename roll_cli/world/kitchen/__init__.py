"""The pybullet kitchen world. pybullet is imported lazily (on :func:`load_world`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from roll_cli.world.kitchen.layout import DEFAULT_WORLD, Layout, load_layout, resolve_world_path

if TYPE_CHECKING:
    from roll_cli.world.kitchen.world import KitchenWorld


def load_world(path: str | Path | None = None, *, gui: bool = False) -> KitchenWorld:
    """Load a world layout file and build its pybullet simulation.

    Args:
        path: The world YAML, or the name of a shipped world (None: :data:`DEFAULT_WORLD`,
            the shipped kitchen).
        gui: Open the pybullet GUI; headless DIRECT mode otherwise.

    Raises:
        SpecError: the file is malformed, violates the schema or names unknown things.
    """
    layout = load_layout(path)
    from roll_cli.world.kitchen.world import KitchenWorld

    return KitchenWorld(layout, gui=gui)


__all__ = ["DEFAULT_WORLD", "KitchenWorld", "Layout", "load_layout", "load_world", "resolve_world_path"]


def __getattr__(name: str) -> object:
    if name == "KitchenWorld":
        from roll_cli.world.kitchen.world import KitchenWorld

        return KitchenWorld
    raise AttributeError(name)
