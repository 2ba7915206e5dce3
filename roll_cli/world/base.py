"""The World protocol: what the plan interpreter needs from a world.

A world owns the simulation clock. The interpreter starts primitives as :class:`Action`
objects and calls :meth:`World.step` once per control tick; each step advances every
running action's controller and the physics by ``dt`` simulated seconds. Nothing else
moves time. A world is built once per session and reset with each run's seed before the
run (``roll collect`` runs many runs in one world object), so the same seed gives the
same run, in the same world object or a fresh one.

Worlds are plug-ins: a *factory* (:class:`WorldFactory`) builds one, and the entry-point
group ``roll.worlds`` maps a world's name to its factory (see
:mod:`roll_cli.world.registry`). A factory may declare its world's interface statically
(:class:`WorldInfo`), so ``roll world list`` need not build it, and
:func:`roll_cli.world.check_world` holds the built world to that declaration.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from roll_cli.core.enums import ActionStatus
from roll_cli.core.errors import SpecError
from roll_cli.expr.compiler import Function


class WorldError(SpecError):
    """A world cannot be built from its files: e.g. a robot description (URDF) that the
    simulator cannot load, or a robot base of a shape the world cannot navigate with.
    A :class:`SpecError` (a world file is wrong), so the CLI exits with code 2."""


@dataclass(frozen=True, slots=True)
class PrimitiveSpec:
    """A primitive action the world offers to plans.

    Attributes:
        name: Name plans call it by (``navigate``, ``grip``, ...).
        params: Parameter names, in order.
        defaults: Default values of optional parameters.
        doc: One line of documentation.
    """

    name: str
    params: tuple[str, ...]
    defaults: Mapping[str, Any] = field(default_factory=dict)
    doc: str = ""

    @property
    def required(self) -> tuple[str, ...]:
        """The parameters without a default."""
        return tuple(p for p in self.params if p not in self.defaults)


@runtime_checkable
class Action(Protocol):
    """A running primitive. The world advances it in :meth:`World.step`.

    Attributes:
        status: RUNNING until it succeeds or fails.
        result: Its value once it succeeded (for example the reached pose).
        failure_class: A failure class name once it failed.
        failure_message: Human-readable detail once it failed.
    """

    status: ActionStatus
    result: Any
    failure_class: str | None
    failure_message: str | None

    def cancel(self) -> None:
        """Stop the action at once (the robot brakes); it will not be advanced again."""
        ...


@runtime_checkable
class World(Protocol):
    """A world: fluents, primitives, functions, and a clock that only :meth:`step` moves."""

    #: Name of the world (the layout's name), recorded with each run.
    name: str
    #: Simulated seconds per control tick.
    dt: float

    @property
    def time(self) -> float:
        """Simulated seconds since the last reset."""
        ...

    def reset(self, seed: int) -> None:
        """Put the world in its initial state for a run, seeding all its noise."""
        ...

    def fluent(self, name: str) -> Any:
        """Current value of fluent ``name``. Raises ``KeyError`` for unknown names."""
        ...

    def fluent_names(self) -> frozenset[str]:
        """All fluent names."""
        ...

    def primitives(self) -> Mapping[str, PrimitiveSpec]:
        """The primitive actions by name."""
        ...

    def start(self, primitive: str, args: Mapping[str, Any]) -> Action:
        """Start a primitive with evaluated arguments. Bad arguments give an action that
        has already FAILED with failure class ``bad-argument``; they never raise."""
        ...

    def step(self) -> None:
        """Advance the world by one control tick (``dt`` simulated seconds)."""
        ...

    def functions(self) -> Mapping[str, Function]:
        """Pure functions of the world state that expressions may call
        (for example ``place_pose("table")``). They never move time."""
        ...

    def close(self) -> None:
        """Release the simulation."""
        ...


#: The fluent types a :class:`WorldInfo` may declare, and what each admits. A trailing
#: ``?`` also admits ``None`` (``string?``: an object name or nothing).
FLUENT_TYPES: tuple[str, ...] = ("bool", "number", "string", "pose", "mapping", "sequence", "any")


@dataclass(frozen=True, slots=True)
class WorldInfo:
    """A world's interface, declared by its factory without building the world.

    ``roll world list`` shows it instead of building each world (the kitchen costs a
    second of pybullet), and :func:`roll_cli.world.check_world` fails when the built
    world differs from it, so a declaration cannot drift from the world.

    Attributes:
        fluents: Fluent name -> type, one of :data:`FLUENT_TYPES` (``?`` admits None).
        primitives: The primitives' names.
        doc: One line saying what the world is.
    """

    fluents: Mapping[str, str]
    primitives: tuple[str, ...]
    doc: str = ""


@dataclass(frozen=True, slots=True)
class MapSource:
    """A world that can be drawn top-down (``roll world show``), before it is drawn.

    Attributes:
        file: What is drawn: the layout file, or the world's name for a world without one.
        name: The world's name (what runs record as their world).
        inputs: The files it was read from (an output may never overwrite them).
        render: ``render(out, path_xy, end_poses)`` writes the PNG ``out`` with a run's
            driven path (a list of (x, y)) or its navigation end poses, each or both None.
    """

    file: str
    name: str
    inputs: tuple[str, ...]
    render: Callable[[Path, Sequence[tuple[float, float]] | None, Sequence[tuple[float, float]] | None], object]


@runtime_checkable
class WorldFactory(Protocol):
    """What an entry point of the group ``roll.worlds`` names: a callable that builds a world.

    ``factory(layout, gui=gui)``: ``layout`` is a world file the user gave (``--world
    FILE``) or ``None`` (the world's own default); a world without files refuses a layout
    with a :class:`WorldError`. ``gui`` asks for a viewer; a world without one ignores
    it. Errors in the user's input are :class:`SpecError` (exit 2).

    Optional attributes a factory may have (a plain function may too, as function
    attributes), all looked up with ``getattr``:

    * ``info``: a :class:`WorldInfo`, the interface declared statically;
    * ``map_of(layout) -> MapSource``: the world can be drawn (``roll world show``);
    * ``check_file(path)``: validate a world file without building the world
      (``roll spec validate``);
    * ``layouts_named(name) -> list[Path]``: the shipped files whose world gives itself
      ``name`` (how ``--world NAME`` and a stored run's world are found by that name).
    """

    def __call__(self, layout: Path | None, *, gui: bool) -> World:
        """Build the world."""
        ...
