"""The files that ship with roll: worlds, the robot, plans and specs (package data).

They are read with :mod:`importlib.resources`, so they are found wherever roll is
installed and whatever the working directory is. A checkout keeps relative symlinks to
them at the old places (``plans/``, ``specs/``, ``data/worlds/``, ``data/robots/``).

One naming rule for every place a shipped file can stand in for a user's file
(``--world``, ``roll evaluate --model``, ``source: {abstraction: NAME}``, a layout's
``urdf:``): a *name* -- no path separator and no file suffix, such as ``kitchen`` or
``b21`` -- is a shipped file; anything else is a path to the user's own file.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import Literal

#: The kinds of shipped files, each a directory under :func:`shipped_root`.
Kind = Literal["worlds", "robots", "plans", "specs"]

#: The file suffix a name of each kind stands for.
SUFFIX: dict[str, str] = {"worlds": ".yaml", "robots": ".urdf", "plans": ".yaml", "specs": ".yaml"}


def shipped_root() -> Path:
    """The directory of roll's shipped files (``roll_cli/data`` in the installed package),
    resolved.

    Raises:
        RuntimeError: roll is installed in a form whose data are not plain files (a zip):
            pybullet needs the robot's URDF on disk, so roll does not support that.
    """
    root = files(__name__)
    if not isinstance(root, Path):  # pragma: no cover - a zipped install
        raise RuntimeError(f"roll's data must be installed as files, not inside {root}")
    return root.resolve()


def shipped_dir(kind: Kind) -> Path:
    """The directory of the shipped files of one kind (``worlds``, ``plans``, ...)."""
    return shipped_root() / kind


def shipped(kind: Kind, name: str) -> Path:
    """The shipped file ``name`` (relative to the kind's directory, e.g.
    ``shipped("specs", "learn/navigation_time.yaml")``). It is not checked to exist."""
    return shipped_dir(kind) / name


def is_name(value: str) -> bool:
    """Whether ``value`` is a *name* (of a shipped file) rather than a path: not empty,
    no ``/`` or ``\\``, no file suffix (no ``.``), not ``~``-prefixed."""
    return bool(value) and not any(c in value for c in "/\\.") and not value.startswith("~")


def names(kind: Kind, under: str = "") -> list[str]:
    """The names of the shipped files of a kind (in ``under``, e.g. ``learn``), sorted."""
    d = shipped_dir(kind) / under
    suffix = SUFFIX[kind]
    return sorted(p.name[: -len(suffix)] for p in d.glob(f"*{suffix}") if p.is_file())


def find(kind: Kind, name: str, under: str = "") -> Path | None:
    """The shipped file a name stands for (``find("worlds", "kitchen")``), or ``None``
    when ``name`` is not a name or no such file ships."""
    if not is_name(name):
        return None
    p = shipped_dir(kind) / under / f"{name}{SUFFIX[kind]}"
    return p if p.is_file() else None


def find_world(name: str) -> Path | None:
    """The shipped world layout called ``name`` (its file stem: ``kitchen``, ``kitchen_small``)."""
    return find("worlds", name)


def default_world() -> Path:
    """The world used when none is given: the shipped kitchen."""
    return shipped("worlds", "kitchen.yaml")


__all__ = ["SUFFIX", "Kind", "default_world", "find", "find_world", "is_name", "names", "shipped", "shipped_dir",
           "shipped_root"]
