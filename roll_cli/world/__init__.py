"""Worlds the interpreter acts in: the World protocol (:mod:`roll_cli.world.base`), the
registry that finds worlds by name (:mod:`roll_cli.world.registry`, entry-point group
``roll.worlds``), the conformance kit :func:`check_world`, and roll's own worlds: the
pybullet kitchen and a toy world.

Import-light: the names below are imported on first use, and nothing here imports
pybullet or a world implementation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from roll_cli.world.conformance import ConformanceReport, WorldConformanceError, check_world
    from roll_cli.world.registry import WorldEntry, WorldRegistry

_LAZY = {"check_world": "conformance", "WorldConformanceError": "conformance", "ConformanceReport": "conformance",
         "WorldRegistry": "registry", "WorldEntry": "registry"}

__all__ = ["ConformanceReport", "WorldConformanceError", "WorldEntry", "WorldRegistry", "check_world"]


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'roll_cli.world' has no attribute {name!r}")
    from importlib import import_module

    return getattr(import_module(f"roll_cli.world.{module}"), name)
