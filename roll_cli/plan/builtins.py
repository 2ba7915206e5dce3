"""The interpreter's own functions and the run state expressions see.

Expressions of plans are evaluated with a :class:`Frame` as their context: a plain
``dict`` of the plan's variables (so bare names are a dict lookup) that also carries the
run's :class:`RunContext`. Functions that need the run (``fluent``, the seeded random
functions, the world's and learned functions supplied to the interpreter) get it from
there, explicitly: there is no module-level state.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import EvaluationError
from roll_cli.expr.compiler import Function

if TYPE_CHECKING:
    from roll_cli.world.base import World


class RunContext:
    """What one run's expressions may reach.

    Attributes:
        world: The world (``fluent`` and ``time`` read it).
        rng: The run's random generator, seeded with the run's seed.
        fns: Late-bound functions by name (the world's, the caller's, learned ones).
    """

    __slots__ = ("fns", "rng", "world")

    def __init__(self, world: World, rng: random.Random, fns: dict[str, Function]) -> None:
        self.world = world
        self.rng = rng
        self.fns = fns


class Frame(dict):  # type: ignore[type-arg]
    """A plan's variables (a dict), plus the run it belongs to.

    Attributes:
        run: The run's context.
        owner: The internal task object of the plan whose frame this is.
        depth: Number of plan calls enclosing this one (the root plan has 0).
    """

    __slots__ = ("depth", "owner", "proxy", "run")

    def __init__(self, run: RunContext, owner: Any = None, depth: int = 0) -> None:
        super().__init__()
        self.run = run
        self.owner = owner
        self.depth = depth
        self.proxy: Any = None


def _fluent(ctx: Frame, name: Any) -> Any:
    try:
        return ctx.run.world.fluent(name)
    except KeyError:
        known = ", ".join(sorted(ctx.run.world.fluent_names()))
        raise EvaluationError(f"unknown fluent {name!r} (known: {known})") from None


def _uniform(ctx: Frame, lo: Any, hi: Any) -> float:
    return ctx.run.rng.uniform(float(lo), float(hi))


def _randint(ctx: Frame, lo: Any, hi: Any) -> int:
    lo_i, hi_i = int(lo), int(hi)
    if hi_i < lo_i:
        raise EvaluationError(f"randint({lo_i}, {hi_i}): empty range")
    return ctx.run.rng.randint(lo_i, hi_i)


def _choice(ctx: Frame, items: Any) -> Any:
    if not isinstance(items, Sequence) or isinstance(items, str) or not items:
        raise EvaluationError("choice() needs a non-empty list")
    return items[ctx.run.rng.randrange(len(items))]


def _time(ctx: Frame) -> float:
    return float(ctx.run.world.time)


def _check_fluent(args: list[Any]) -> str | None:
    if args and args[0] is not None and not isinstance(args[0], str):
        return "fluent() needs a fluent name (text)"
    return None


#: The interpreter's functions, always available to plans.
BUILTIN_FUNCTIONS: dict[str, Function] = {
    "fluent": Function(_fluent, 1, 1, needs_ctx=True, check=_check_fluent,
                       doc="fluent(name): the current value of a world fluent"),
    "uniform": Function(_uniform, 2, 2, needs_ctx=True, doc="uniform(lo, hi): seeded random number"),
    "randint": Function(_randint, 2, 2, needs_ctx=True, doc="randint(lo, hi): seeded random integer, inclusive"),
    "choice": Function(_choice, 1, 1, needs_ctx=True, doc="choice(list): seeded random item"),
    "time": Function(_time, 0, 0, needs_ctx=True, doc="time(): simulated seconds since the run began"),
}


def late_bound(name: str) -> Function:
    """A placeholder for function ``name`` that the interpreter supplies at run time.

    Plans are compiled before the world or the learned models exist; this placeholder
    looks the implementation up in the run's context on each call.
    """

    def call(ctx: Frame, *args: Any) -> Any:
        f = ctx.run.fns[name]
        if f.needs_ctx:
            return f.fn(ctx, *args)
        return f.fn(*args)

    return Function(call, 0, None, needs_ctx=True, doc=f"{name}: supplied at run time")


__all__ = ["BUILTIN_FUNCTIONS", "Frame", "RunContext", "late_bound"]
