"""Wiring shared by the stages: the world, the plan library and the functions plans call.

Everything is built per command and passed explicitly: there is no current world, run
or store anywhere.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roll_cli.core.errors import SpecError
from roll_cli.core.outputs import OutputPolicy, sqlite_files
from roll_cli.expr.compiler import Function


@dataclass
class Session:
    """A world with its plan library, the functions plans may call, and extra listeners.

    Attributes:
        world: The world (the pybullet kitchen unless a toy world was asked for).
        library: The loaded plan library.
        functions: World functions plus learned functions, by name.
        plan_file: The plan file the library was loaded from.
    """

    world: Any
    library: Any
    functions: dict[str, Function]
    plan_file: str
    learned: dict[str, Function] = field(default_factory=dict)

    def close(self) -> None:
        """Release the simulation."""
        self.world.close()


def open_world(world_file: str | None, *, gui: bool = False) -> Any:
    """Load a world: a kitchen layout file, or ``toy`` for the kinematic test world."""
    if world_file == "toy":
        from roll_cli.world.toy import ToyWorld

        return ToyWorld()
    if gui and sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise SpecError("--gui needs a display, and DISPLAY is not set (run without --gui, or under xvfb-run)")
    from roll_cli.world.kitchen import load_world

    return load_world(world_file, gui=gui)


def open_session(plan_file: str | Path, *, world_file: str | None = None, gui: bool = False,
                 learned: Mapping[str, Function] | None = None) -> Session:
    """Load the world and the plans, checking every plan against the world's primitives.

    Args:
        plan_file: The plan file (its imports are loaded too).
        world_file: A world layout file, ``toy``, or ``None`` for the default kitchen.
        gui: Open pybullet's GUI.
        learned: Learned functions (by name) the plans may call.
    """
    from roll_cli.plan import load_library
    from roll_cli.spec.files import regular_file

    regular_file(plan_file, what="plan file")  # before the world is built: never open a FIFO or a directory
    world = open_world(world_file, gui=gui)
    try:
        functions: dict[str, Function] = dict(world.functions())
        if learned:
            from roll_cli.learning import bind_fallbacks

            bind_fallbacks(learned, functions)  # programmed defaults come from the world
            functions.update(learned)
        library = load_library(plan_file, primitives=world.primitives(), functions=tuple(functions))
    except BaseException:
        world.close()
        raise
    return Session(world=world, library=library, functions=functions, plan_file=str(plan_file),
                   learned=dict(learned or {}))


def learning_specs_for(plan_file: str | Path | None, learned_specs: Sequence[str | Path] = ()) -> list[Path]:
    """The learning specs whose functions a run of ``plan_file`` gets: those given with
    ``--learned``, then those the plan files declare under ``learned:``
    (:func:`roll_cli.plan.declared_learning_specs`) -- except a declared one that is a
    given file, or provides the same function as one (``--learned`` overrides the plan's
    choice, e.g. the natural model instead of the plan's navigation-time model).

    Raises:
        SpecError: a bad plan file or learning spec (missing, malformed, outside the
            allowed directories).
    """
    given = [Path(f) for f in learned_specs]
    if plan_file is None:
        return given
    from roll_cli.plan import declared_learning_specs
    from roll_cli.spec.files import real_path, regular_file

    regular_file(plan_file, what="plan file")
    declared = declared_learning_specs(plan_file)
    if not declared:
        return given
    from roll_cli.learning import load_learning_spec

    given_files = {real_path(f) for f in given}
    given_functions = {load_learning_spec(f).function for f in given}
    out = list(given)
    for f in declared:
        if real_path(f) in given_files or load_learning_spec(f).function in given_functions:
            continue
        out.append(f)
    return out


def parse_args_yaml(text: str | None) -> dict[str, Any]:
    """Parse ``--args`` (a YAML mapping, e.g. ``'{n: 30}'``) safely."""
    if not text:
        return {}
    from roll_cli.spec.loader import load_yaml_text

    doc = load_yaml_text(text, file="--args")
    if not isinstance(doc, dict):
        raise SpecError("--args must be a YAML mapping, e.g. '{n: 30}'", file="--args")
    return dict(doc)



def output_policy(force: bool, store_url: str | None = None,
                  inputs: tuple[str | Path | None, ...] = ()) -> OutputPolicy:
    """The policy of a command that writes files (:mod:`roll_cli.core.outputs`): the
    store's SQLite file (and its side files) and the command's inputs are never written."""
    protected: tuple[Path, ...] = ()
    if store_url is not None:
        from roll_cli.store.engine import parse_target

        protected = sqlite_files(parse_target(store_url).path)
    return OutputPolicy(force, protected).protecting(*inputs)
