"""A conformance kit for worlds, like Gymnasium's ``check_env``: :func:`check_world`.

A world author runs it in their tests::

    from roll_cli.world import check_world
    check_world(make_world, primitive_args={"drive-to": {"cell": [2, 3]}})

It checks what roll relies on (``roll_cli/world/base.py``), each failure named by its
check:

* ``reset``: ``reset(seed)`` puts the clock at 0; ``dt`` is a positive number;
* ``declaration``: the factory's :class:`~roll_cli.world.base.WorldInfo` (or the
  ``fluent_types`` given) matches the world: the same fluents and primitives, known types;
* ``fluents``: every declared fluent can be read and has its declared type at every tick;
  an unknown name raises ``KeyError``; reading fluents never moves time;
* ``primitive NAME``: bad arguments (none, for a primitive with required parameters;
  an unknown primitive) give an action already FAILED with ``bad-argument`` and never
  raise; started with the arguments given (or none, when it needs none) it runs, then
  ends SUCCEEDED, or FAILED with a failure class; once ended it never changes again;
* ``cancel NAME``: a cancelled action never changes again (whatever status it shows);
* ``time``: every ``step()`` moves the clock forward by ``dt``, and only ``step()`` does;
* ``determinism``: two resets with the same seed give the same fluent trace (and, given
  a factory, so does a fresh world);
* ``close``: ``close()`` returns.

All checks run; :class:`WorldConformanceError` lists every one that failed. The world is
closed at the end (a world given as an object is consumed).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roll_cli.core.enums import ActionStatus, FailureClass
from roll_cli.core.geometry import Pose
from roll_cli.world.base import FLUENT_TYPES, Action, World, WorldError, WorldFactory, WorldInfo

#: A name no world has, to check that unknown fluents and primitives are refused.
NO_SUCH = "__roll_conformance_no_such_name__"

_TYPES: dict[str, Callable[[Any], bool]] = {
    "bool": lambda v: isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "string": lambda v: isinstance(v, str),
    "pose": lambda v: isinstance(v, Pose),
    "mapping": lambda v: isinstance(v, Mapping),
    "sequence": lambda v: isinstance(v, list | tuple),
    "any": lambda v: True,
}


class WorldConformanceError(WorldError):
    """A world fails :func:`check_world`.

    Attributes:
        failures: One line per failed check, each starting with the check's name.
    """

    def __init__(self, world: str, failures: list[str]) -> None:
        self.failures = tuple(failures)
        super().__init__(f"world {world!r} fails {len(failures)} conformance check(s):\n"
                         + "\n".join(f"- {f}" for f in failures))


@dataclass(slots=True)
class ConformanceReport:
    """What :func:`check_world` checked (returned when every check passed).

    Attributes:
        world: The world's name.
        checks: The checks that ran, in order.
        not_run: Primitives that were not run (they need arguments the kit cannot invent:
            give them as ``primitive_args``), with only their bad-argument check done.
        still_running: Primitives still RUNNING after ``ticks`` ticks (not a failure).
    """

    world: str
    checks: list[str] = field(default_factory=list)
    not_run: list[str] = field(default_factory=list)
    still_running: list[str] = field(default_factory=list)


def check_world(world_or_factory: World | WorldFactory, *, seed: int = 0, ticks: int = 200,
                primitive_args: Mapping[str, Mapping[str, Any]] | None = None,
                fluent_types: Mapping[str, str] | None = None) -> ConformanceReport:
    """Check a world against the World protocol (see the module doc).

    Args:
        world_or_factory: A world, or a factory (``factory(None, gui=False)``: then its
            ``info`` is the declaration checked, and a second, fresh world is built for
            the determinism check).
        seed: The seed of every reset.
        ticks: The most ticks a primitive is run (and the idle trace's length).
        primitive_args: Arguments to start primitives with, by name; a primitive without
            required parameters is run with none when it is not given here.
        fluent_types: Fluent name -> type (:data:`~roll_cli.world.base.FLUENT_TYPES`),
            overriding the factory's declaration.

    Raises:
        WorldConformanceError: listing every failed check.
    """
    factory: WorldFactory | None = None
    if hasattr(world_or_factory, "step"):
        world: World = world_or_factory  # type: ignore[assignment]
    else:
        factory = world_or_factory  # type: ignore[assignment]
        world = factory(None, gui=False)
    info = getattr(factory, "info", None)
    declared = dict(fluent_types) if fluent_types is not None else (
        dict(info.fluents) if isinstance(info, WorldInfo) else None)
    kit = _Kit(world, seed, ticks, dict(primitive_args or {}), declared)
    try:
        kit.run("reset", kit.check_reset)
        kit.run("declaration", lambda: kit.check_declaration(info if isinstance(info, WorldInfo) else None))
        kit.run("fluents", kit.check_fluents)
        kit.run("primitive (unknown)", kit.check_unknown_primitive)
        for name in sorted(world.primitives()):
            kit.run(f"primitive {name}", lambda n=name: kit.check_primitive(n))
            if kit.args_for(name) is not None:
                kit.run(f"cancel {name}", lambda n=name: kit.check_cancel(n))
        kit.run("determinism", lambda: kit.check_determinism(factory))
    finally:
        kit.run("close", world.close)
    if kit.failures:
        raise WorldConformanceError(str(getattr(world, "name", "?")), kit.failures)
    return kit.report


class _Failed(Exception):
    """One check failed (its message is the failure)."""


class _Kit:
    """The state of one :func:`check_world`."""

    def __init__(self, world: World, seed: int, ticks: int, args: dict[str, Mapping[str, Any]],
                 declared: dict[str, str] | None) -> None:
        self.world = world
        self.seed = seed
        self.ticks = ticks
        self.args = args
        self.declared = declared
        self.failures: list[str] = []
        self.report = ConformanceReport(str(getattr(world, "name", "?")))

    def run(self, check: str, fn: Callable[[], object]) -> None:
        """Run one check, recording its failure (an exception it raises is one too)."""
        self.report.checks.append(check)
        try:
            fn()
        except _Failed as exc:
            self.failures.append(f"{check}: {exc}")
        except Exception as exc:
            self.failures.append(f"{check}: raised {type(exc).__name__}: {exc}")

    def args_for(self, name: str) -> Mapping[str, Any] | None:
        """The arguments to run primitive ``name`` with, or ``None`` (it is not run)."""
        if name in self.args:
            return self.args[name]
        return {} if not self.world.primitives()[name].required else None

    # ------------------------------------------------------------------ checks
    def check_reset(self) -> None:
        dt = self.world.dt
        if isinstance(dt, bool) or not isinstance(dt, int | float) or not math.isfinite(dt) or dt <= 0:
            raise _Failed(f"dt is {dt!r}, not a positive number of seconds")
        self.world.reset(self.seed)
        if self.world.time != 0:
            raise _Failed(f"time is {self.world.time!r} after reset({self.seed}), not 0")

    def check_declaration(self, info: WorldInfo | None) -> None:
        problems: list[str] = []
        names = set(self.world.fluent_names())
        if self.declared is not None:
            problems += [f"fluent {n!r} is not declared" for n in sorted(names - set(self.declared))]
            problems += [f"declared fluent {n!r} is not among fluent_names()"
                         for n in sorted(set(self.declared) - names)]
            problems += [f"fluent {n!r} has unknown type {t!r} (known: {', '.join(FLUENT_TYPES)}, each with ?)"
                         for n, t in sorted(self.declared.items()) if t.removesuffix("?") not in _TYPES]
        if info is not None:
            prims = set(self.world.primitives())
            problems += [f"primitive {p!r} is not declared" for p in sorted(prims - set(info.primitives))]
            problems += [f"declared primitive {p!r} is not among primitives()"
                         for p in sorted(set(info.primitives) - prims)]
        for key, spec in self.world.primitives().items():
            if getattr(spec, "name", None) != key:
                problems.append(f"primitives()[{key!r}] is not a PrimitiveSpec named {key!r}")
        if problems:
            raise _Failed("; ".join(problems))

    def check_fluents(self) -> None:
        self.world.reset(self.seed)
        problems: list[str] = []
        t0 = self.world.time
        self._read_fluents(problems)
        self.world.functions()
        if self.world.time != t0:
            problems.append("reading the fluents moved time")
        try:
            self.world.fluent(NO_SUCH)
            problems.append(f"fluent({NO_SUCH!r}) returned instead of raising KeyError")
        except KeyError:
            pass
        except Exception as exc:
            problems.append(f"fluent of an unknown name raised {type(exc).__name__}, not KeyError")
        for _ in range(min(self.ticks, 10)):
            self._step(problems)
            self._read_fluents(problems)
        if problems:
            raise _Failed("; ".join(dict.fromkeys(problems)))

    def check_unknown_primitive(self) -> None:
        self.world.reset(self.seed)
        self._expect_bad_argument(NO_SUCH, {}, "an unknown primitive")

    def check_primitive(self, name: str) -> None:
        spec = self.world.primitives()[name]
        self.world.reset(self.seed)
        if spec.required:
            self._expect_bad_argument(name, {}, f"no arguments (it requires {', '.join(spec.required)})")
        args = self.args_for(name)
        if args is None:
            self.report.not_run.append(name)
            return
        self.world.reset(self.seed)
        problems: list[str] = []
        action = self.world.start(name, args)
        self._action_state(action, problems)
        for _ in range(self.ticks):
            if action.status is not ActionStatus.RUNNING:
                break
            self._step(problems)
            self._read_fluents(problems)
            self._action_state(action, problems)
        if action.status is ActionStatus.RUNNING:
            self.report.still_running.append(name)
        else:
            self._stays(action, problems, "once ended")
        if problems:
            raise _Failed("; ".join(dict.fromkeys(problems)))

    def check_cancel(self, name: str) -> None:
        args = self.args_for(name)
        assert args is not None
        self.world.reset(self.seed)
        problems: list[str] = []
        action = self.world.start(name, args)
        if action.status is ActionStatus.RUNNING:
            self._step(problems)
        action.cancel()  # of an ended action too: then it must change nothing
        # the protocol does not say what status a cancelled action shows (the kitchen's
        # stay RUNNING, the toy's become FAILED 'cancelled'): only that nothing changes
        self._stays(action, problems, "once cancelled")
        if problems:
            raise _Failed("; ".join(dict.fromkeys(problems)))

    def check_determinism(self, factory: WorldFactory | None) -> None:
        first = self._trace(self.world)
        again = self._trace(self.world)
        where = _first_difference(first, again)
        if where is not None:
            raise _Failed(f"two resets with seed {self.seed} give different fluent traces ({where})")
        if factory is not None:
            fresh = factory(None, gui=False)
            try:
                other = self._trace(fresh)
            finally:
                fresh.close()
            where = _first_difference(first, other)
            if where is not None:
                raise _Failed(f"a fresh world reset with seed {self.seed} gives another fluent trace ({where})")

    # ------------------------------------------------------------------ helpers
    def _expect_bad_argument(self, name: str, args: Mapping[str, Any], what: str) -> None:
        try:
            action = self.world.start(name, args)
        except Exception as exc:
            raise _Failed(f"start with {what} raised {type(exc).__name__}: {exc}; bad arguments must give an "
                          "action already FAILED with bad-argument") from None
        if action.status is not ActionStatus.FAILED or action.failure_class != FailureClass.BAD_ARGUMENT:
            raise _Failed(f"start with {what} gave an action {action.status} ({action.failure_class!r}), not "
                          "already FAILED with bad-argument")
        self._stays(action, [], "")

    def _step(self, problems: list[str]) -> None:
        before = self.world.time
        self.world.step()
        after = self.world.time
        if not after > before:
            problems.append(f"time: step() moved time from {before!r} to {after!r}, not forward")
        elif abs(after - before - self.world.dt) > 1e-6 * max(1.0, self.world.dt):
            problems.append(f"time: step() moved time by {after - before!r}, not dt = {self.world.dt!r}")

    def _read_fluents(self, problems: list[str]) -> dict[str, Any]:
        values: dict[str, Any] = {}
        for n in sorted(self.world.fluent_names()):
            try:
                values[n] = v = self.world.fluent(n)
            except Exception as exc:
                problems.append(f"fluent {n!r} cannot be read: {type(exc).__name__}: {exc}")
                continue
            t = (self.declared or {}).get(n)
            if t is not None and t.removesuffix("?") in _TYPES and not (
                    (v is None and t.endswith("?")) or _TYPES[t.removesuffix("?")](v)):
                problems.append(f"fluent {n!r} is a {type(v).__name__} ({v!r:.40}), not the declared {t}")
        return values

    def _action_state(self, action: Action, problems: list[str]) -> None:
        if not isinstance(action.status, ActionStatus):
            problems.append(f"status {action.status!r} is not an ActionStatus")
        elif action.status is ActionStatus.FAILED:
            if not isinstance(action.failure_class, str) or not action.failure_class:
                problems.append(f"a FAILED action has failure class {action.failure_class!r}, not a name")
        elif action.status is ActionStatus.SUCCEEDED and action.failure_class is not None:
            problems.append(f"a SUCCEEDED action has failure class {action.failure_class!r}")

    def _stays(self, action: Action, problems: list[str], when: str) -> None:
        state = (action.status, action.failure_class, repr(action.result))
        for _ in range(3):
            self._step(problems)
            if (action.status, action.failure_class, repr(action.result)) != state:
                problems.append(f"the action changed {when} ({state[0]} -> {action.status}): it was advanced again")
                break
        self._action_state(action, problems)
        if problems and not when:
            raise _Failed("; ".join(problems))

    def _trace(self, world: World) -> list[tuple[float, dict[str, str], str]]:
        """Reset, run each runnable primitive in turn (to its end or ``ticks``), and
        record time, every fluent (as ``repr``, exact for floats) and the action status
        at every tick; an idle world for ``ticks`` ticks when none can be run."""
        world.reset(self.seed)
        out: list[tuple[float, dict[str, str], str]] = []
        names = sorted(world.fluent_names())

        def sample(status: str) -> None:
            out.append((world.time, {n: repr(world.fluent(n)) for n in names}, status))

        sample("reset")
        runnable = [p for p in sorted(world.primitives()) if self.args_for(p) is not None]
        for p in runnable:
            action = world.start(p, self.args_for(p) or {})
            for _ in range(self.ticks):
                if action.status is not ActionStatus.RUNNING:
                    break
                world.step()
                sample(f"{p}:{action.status}")
            if action.status is ActionStatus.RUNNING:
                action.cancel()
            sample(f"{p}:{action.status}:{action.failure_class}")
        if not runnable:
            for _ in range(self.ticks):
                world.step()
                sample("idle")
        return out


def _first_difference(a: list[tuple[float, dict[str, str], str]],
                      b: list[tuple[float, dict[str, str], str]]) -> str | None:
    """Where two traces first differ (``None``: they do not)."""
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x[0] != y[0]:
            return f"sample {i}: time {x[0]!r} against {y[0]!r}"
        for n in x[1]:
            if x[1][n] != y[1].get(n):
                return f"sample {i} at time {x[0]!r}: fluent {n!r} is {x[1][n]:.60} against {y[1].get(n)!s:.60}"
        if x[2] != y[2]:
            return f"sample {i} at time {x[0]!r}: action {x[2]} against {y[2]}"
    if len(a) != len(b):
        return f"{len(a)} samples against {len(b)}"
    return None


def check_factory(factory: WorldFactory, layout: Path | None = None, **kwargs: Any) -> ConformanceReport:
    """:func:`check_world` of the world ``factory`` builds from ``layout`` (a layout file
    of a world built from files); keyword arguments as for :func:`check_world`."""
    if layout is None:
        return check_world(factory, **kwargs)

    class _WithLayout:
        info = getattr(factory, "info", None)

        def __call__(self, _layout: Path | None, *, gui: bool) -> World:
            return factory(layout, gui=gui)

    return check_world(_WithLayout(), **kwargs)


__all__ = ["ConformanceReport", "WorldConformanceError", "check_factory", "check_world"]
