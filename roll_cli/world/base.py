"""The World protocol: what the plan interpreter needs from a world.

A world owns the simulation clock. The interpreter starts primitives as :class:`Action`
objects and calls :meth:`World.step` once per control tick; each step advances every
running action's controller and the physics by ``dt`` simulated seconds. Nothing else
moves time. A world is created for one run and reset with the run's seed, so the same
seed gives the same run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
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
