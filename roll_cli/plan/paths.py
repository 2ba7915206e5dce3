"""Task paths and the globs that address them: the one task-path matcher.

The interpreter names each task by its path (:attr:`roll_cli.core.records.TaskInfo.path`,
``/set-the-table/fetch/go-to/navigate``). A path is made of the names of plans and
primitives only: a control construct (``par``, ``with-retry``, ``for-each``, ...) is a
task whose own path ends in its keyword (``/set-the-table/par``), but the tasks inside
it have the path of the enclosing plan call (``/set-the-table/pick-up``), so a
construct's keyword is never a segment in the middle of a path.

Experience automata anchor on a glob over these paths (``task-path:``) and the learning
agenda writes such globs; both compile them here, so a pattern means the same, and is
rejected for the same reasons, everywhere. An anchor may end in a position, ``[n]``
(:func:`split_position`): the n-th matching task of each enclosing plan call. What a
plan library can produce is enumerated statically by :func:`library_sites`, for the
warnings of ``roll spec validate``. The semantics are documented in docs/automata.md
("Task-path globs", "Positions").
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

from roll_cli.core.enums import SEP, TaskKind

from . import ast

#: Any number (zero or more) of whole segments.
_ANY_SEGMENTS = r"(?:/[^/]+)*"

#: Names of the tasks of control constructs (their kind's value): never a middle segment.
CONSTRUCT_NAMES: frozenset[str] = frozenset(k.value for k in TaskKind if k not in (TaskKind.PLAN, TaskKind.PRIMITIVE))

#: Constructs whose body can begin the same call sites more than once in one plan call.
_REPEATING = (ast.Loop, ast.ForEach, ast.WithRetry)

#: A trailing position: ``[`` anything ``]`` at the end.
_POSITION = re.compile(r"\[([^\[\]]*)\]\Z")

#: Deepest plan-call nesting :func:`library_sites` follows.
MAX_STATIC_DEPTH = 16
#: How often one plan may be on the stack of calls :func:`library_sites` follows (a
#: recursive plan is followed one level deep; deeper paths repeat the same names).
_RECURSION = 2


def compile_task_path(pattern: str) -> re.Pattern[str]:
    """Compile a task-path glob to a regular expression over :attr:`TaskInfo.path`.

    Semantics: the pattern is split at ``/`` into segments. ``**`` matches zero or more
    whole segments; ``*`` matches any run of characters inside one segment and ``?`` one
    character; everything else matches itself. A pattern starting with ``/`` is anchored
    at the root task; one without a leading ``/`` may match starting at any depth (as if
    it began with ``/**/``). The whole path must match, so the last segment names the
    task itself. Leading and trailing white space is ignored. Use the result's
    ``match`` (it ends in ``\\Z``). A position (``go-to[2]``) is not part of the glob:
    split it off first with :func:`split_position`.

    Raises:
        ValueError: an empty pattern, empty segments, ``**`` inside a segment, or a
            ``[`` or ``]`` (no task name has one).
    """
    pat = pattern.strip()
    anchored = pat.startswith(SEP)
    body = pat.strip(SEP)
    if not body:
        raise ValueError("the pattern is empty")
    if "[" in body or "]" in body:
        raise ValueError("'[' and ']' are no part of a task name; a position is written once, "
                         "at the end of a task-path anchor (go-to[2])")
    segs = body.split(SEP)
    parts: list[str] = [] if anchored else [_ANY_SEGMENTS]
    for seg in segs:
        if not seg:
            raise ValueError("the pattern has an empty segment ('//')")
        if seg == "**":
            parts.append(_ANY_SEGMENTS)
            continue
        if "**" in seg:
            raise ValueError(f"'**' must be a whole segment, not part of {seg!r}")
        out = ["/"]
        for ch in seg:
            if ch == "*":
                out.append("[^/]*")
            elif ch == "?":
                out.append("[^/]")
            else:
                out.append(re.escape(ch))
        parts.append("".join(out))
    return re.compile("".join(parts) + r"\Z")


def split_position(target: str) -> tuple[str, int | None]:
    """Split an anchor's target into the name or glob and its position:
    ``"place-object/go-to[2]"`` -> ``("place-object/go-to", 2)``, ``"go-to"`` ->
    ``("go-to", None)``.

    The position n (1, 2, ...) selects, among the tasks the rest matches, the n-th to
    begin inside the same enclosing plan call (docs/automata.md, "Positions").

    Raises:
        ValueError: the position is not a whole number of 1 or more, is not at the end,
            or follows a ``**`` or ``/`` (it needs a named last segment).
    """
    text = target.strip()
    m = _POSITION.search(text)
    if m is None:
        if "[" in text or "]" in text:
            raise ValueError("a position is written [n] at the very end (go-to[2]), once")
        return text, None
    body, raw = text[:m.start()], m.group(1).strip()
    if "[" in body or "]" in body:
        raise ValueError("a position is written [n] at the very end (go-to[2]), once")
    if not (raw.isascii() and raw.isdigit()):
        raise ValueError(f"position [{raw}] must be a whole number, 1 or more")
    n = int(raw)
    if n < 1:
        raise ValueError(f"position [{raw}]: positions count from 1")
    last = body.rstrip().rsplit(SEP, 1)[-1]
    if not last or last == "**":
        raise ValueError(f"position [{raw}] needs a named last segment before it, not {last or SEP!r}")
    return body.rstrip(), n


def construct_segments(glob: str) -> list[str]:
    """The literal segments of ``glob`` before its last one that are construct keywords
    (``par`` in ``/set-the-table/par/pick-up``): such a pattern can match no task, since
    the tasks inside a construct have the enclosing plan call's path."""
    segs = [s for s in glob.strip().strip(SEP).split(SEP) if s]
    return [s for s in segs[:-1] if s in CONSTRUCT_NAMES]


@dataclass(frozen=True, slots=True)
class Site:
    """A task a plan library can begin, found statically (:func:`library_sites`).

    Attributes:
        path: Its task path when the root plan is run.
        call: Which enclosing plan call begins it: the same number for the tasks of one
            call of a plan's body (a negative number of its own for a root task).
        repeats: Whether one enclosing plan call can begin it more than once (it is in a
            ``loop``, ``for-each`` or ``with-retry`` of that plan's body).
        kind: The task's kind.
    """

    path: str
    call: int
    repeats: bool
    kind: TaskKind


def library_sites(plans: Mapping[str, ast.PlanDef]) -> list[Site]:
    """Every task a run of any plan of ``plans`` (as the root plan) can begin, by call
    site: each plan's root task and, recursively, the steps of the plans it calls (a
    recursive call is followed one level deep, and no deeper than :data:`MAX_STATIC_DEPTH`
    plan calls). Used by the static warnings of experience specs; the run itself never
    reads this."""
    out: list[Site] = []
    calls = [0]
    for i, name in enumerate(plans):
        out.append(Site(SEP + name, -1 - i, False, TaskKind.PLAN))  # a root is alone in its run
        _plan_sites(plans, name, SEP + name, (name,), calls, out)
    return out


def _plan_sites(plans: Mapping[str, ast.PlanDef], name: str, prefix: str, stack: tuple[str, ...],
                calls: list[int], out: list[Site]) -> None:
    plan = plans.get(name)
    if plan is None or len(stack) > MAX_STATIC_DEPTH:
        return
    calls[0] += 1
    _step_sites(plans, plan.body, prefix, calls[0], False, stack, calls, out)


def _step_sites(plans: Mapping[str, ast.PlanDef], steps: tuple[ast.Step, ...], prefix: str, call: int,
                repeats: bool, stack: tuple[str, ...], calls: list[int], out: list[Site]) -> None:
    for step in steps:
        if isinstance(step, ast.Return):
            continue
        if isinstance(step, ast.CallPlan | ast.CallPrimitive):
            path = prefix + SEP + step.name
            out.append(Site(path, call, repeats, step.kind))
            if isinstance(step, ast.CallPlan) and stack.count(step.name) < _RECURSION:
                _plan_sites(plans, step.name, path, (*stack, step.name), calls, out)
            continue
        out.append(Site(prefix + SEP + step.kind.value, call, repeats, step.kind))
        _step_sites(plans, step.children(), prefix, call, repeats or isinstance(step, _REPEATING), stack,
                    calls, out)


def position_reachable(sites: list[Site], regex: re.Pattern[str], position: int,
                       kinds: frozenset[TaskKind] | None = None) -> bool:
    """Whether some enclosing plan call can begin ``position`` tasks that ``regex``
    matches (of ``kinds``, if given): it has that many matching call sites, or one that
    repeats."""
    per_call: dict[int, int] = {}
    for s in sites:
        if (kinds is None or s.kind in kinds) and regex.match(s.path):
            if s.repeats:
                return True
            n = per_call[s.call] = per_call.get(s.call, 0) + 1
            if n >= position:
                return True
    return False
