"""Anchor kinds: what an automaton's invariant anchors it to, one class per kind.

Each kind of program anchor (``plan-execution``, ``task-label``, ``task-path``) and the
pure ``fluent`` anchor is a subclass of :class:`Anchor` in :data:`ANCHORS`. The class
says everything the kind needs, in one place:

* ``key``: its key in the invariant (the schema, ``experience.schema.json``, lists it);
* :meth:`Anchor.parse`: what the target compiles to when the spec is loaded (the
  task-path glob; a position ``[n]``), with the load-time error;
* :meth:`Anchor.check_target` and :meth:`Anchor.variables`: the static checks against
  the plan library and the world's primitives (unknown targets; the locals a
  ``local("x")`` of the anchored task may read); :meth:`Anchor.warnings`: what is
  legal but can match nothing in the plans known (a path no plan produces, a position
  no plan call reaches), a warning with the file and line;
* :meth:`Anchor.index`: where the runtime files the automaton, in an
  :class:`AnchorIndex`, so that a task event finds the automata it may activate with a
  dictionary lookup instead of a scan.

:class:`AnchorIndex` is the runtime's side: a family of automata per way of looking a
task up (by its name, its label, a scan of path patterns; the positional anchors,
which count; the fluent anchors, watched each tick). ``AutomataListener.on_task_begin``
reads these families directly: that is the benchmarked hot path, so a new family (a
kind that looks tasks up another way) is added here *and* to the one-line pre-check
there. Positional anchors cost nothing unless a spec has one: the listener then swaps
in task hooks that also count (``AutomataListener._begin_counting``). See
docs/automata.md, "Where to add an anchor kind".
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from roll_cli.core.enums import SEP, AnchorKind, TaskKind
from roll_cli.expr import Compiled
from roll_cli.plan.paths import (
    Site,
    compile_task_path,
    construct_segments,
    position_reachable,
    split_position,
)
from roll_cli.world.base import PrimitiveSpec

if TYPE_CHECKING:
    from roll_cli.core.records import TaskInfo

    from .state import _Node

#: Task kinds a ``plan-execution`` anchor matches (a control construct has no name of its own).
PLANLIKE = (TaskKind.PLAN, TaskKind.PRIMITIVE)


@dataclass(frozen=True, slots=True)
class Invariant:
    """The anchor of an automaton.

    Attributes:
        program: The program anchor (plan-execution, task-label or task-path), or
            ``None`` for a pure fluent anchor.
        target: The plan/primitive name, the label, or the path pattern.
        fluent: The fluent condition as written (a bare fluent name or an expression),
            or ``None``. Combined with a program anchor, the automaton is active while
            the task runs and the condition holds.
        condition: The compiled fluent condition.
        path_regex: The compiled task-path pattern (task-path anchors, and positional
            plan-execution anchors: any path ending in the name).
        line: Line of the invariant in the spec file.
        position: The ``[n]`` of a positional anchor (``target`` is written without
            it): the anchor matches the n-th matching task to begin inside each
            enclosing plan call; ``None``: every matching task.
    """

    program: AnchorKind | None
    target: str | None
    fluent: str | None
    condition: Compiled | None
    path_regex: re.Pattern[str] | None = None
    line: int | None = None
    position: int | None = None

    @property
    def kind(self) -> AnchorKind:
        """The program anchor's kind, or :attr:`AnchorKind.FLUENT` for a pure fluent anchor."""
        return self.program if self.program is not None else AnchorKind.FLUENT

    @property
    def anchor(self) -> Anchor:
        """The behaviour of this invariant's kind (:data:`ANCHORS`)."""
        return ANCHORS[self.kind]

    @property
    def has_task(self) -> bool:
        """True if activations are anchored to a task (a program anchor)."""
        return self.program is not None

    @property
    def written(self) -> str | None:
        """The target as written: with its position, ``go-to[2]``."""
        if self.position is None or self.target is None:
            return self.target
        return f"{self.target}[{self.position}]"

    def describe(self) -> str:
        """One-line text form, e.g. ``plan-execution: navigate, fluent: carrying``."""
        parts = []
        if self.program is not None:
            parts.append(f"{self.program.value}: {self.written}")
        if self.fluent is not None:
            parts.append(f"fluent: {self.fluent}")
        return ", ".join(parts)


class AnchorIndex:
    """The runtime's index of automata by anchor, filled by :meth:`Anchor.index`.

    Attributes:
        by_name: ``plan-execution`` automata by plan or primitive name.
        by_label: ``task-label`` automata by label.
        path_nodes: ``task-path`` automata (their patterns are tried on every task).
        positional: Positional automata (``go-to[2]``, of either kind): tried on every
            task and counted per enclosing plan call, by the counting hooks only.
        root_fluent: Root automata anchored to a fluent alone (watched from the run's
            begin); a child anchored to a fluent alone is in its parent node's
            ``fluent_children`` instead.
    """

    __slots__ = ("by_label", "by_name", "path_nodes", "positional", "root_fluent")

    def __init__(self) -> None:
        self.by_name: dict[str, tuple[_Node, ...]] = {}
        self.by_label: dict[str, tuple[_Node, ...]] = {}
        self.path_nodes: tuple[_Node, ...] = ()
        self.positional: tuple[_Node, ...] = ()
        self.root_fluent: tuple[_Node, ...] = ()

    def candidates(self, task: TaskInfo, named: tuple[_Node, ...] | None) -> list[_Node]:
        """The automata whose program anchor matches ``task`` (unordered; ``named`` is
        ``by_name.get(task.name)``, already looked up by the caller)."""
        cands: list[_Node] = []
        if named is not None and task.kind in PLANLIKE:
            cands.extend(named)
        if task.label is not None:
            lab = self.by_label.get(task.label)
            if lab is not None:
                cands.extend(lab)
        for node in self.path_nodes:
            assert node.regex is not None
            if node.regex.match(task.path):
                cands.append(node)
        return cands


class Anchor:
    """One kind of anchor. Override points: every method; ``kind`` and ``key`` are the
    kind's enum value and its key in the invariant (``None``: not a program anchor)."""

    kind: ClassVar[AnchorKind]
    key: ClassVar[str | None] = None
    #: The task kinds a positional anchor of this kind counts (``None``: every kind).
    task_kinds: ClassVar[frozenset[TaskKind] | None] = None

    def parse(self, target: str) -> tuple[str, re.Pattern[str] | None, int | None]:
        """What ``target`` compiles to at load time: the target without its position,
        the pattern (kept as ``Invariant.path_regex``) and the position. A kind that
        takes no position refuses one.

        Raises:
            ValueError: the target is not valid for this kind (the message follows
                ``"{key} {target!r}: "`` in the spec error).
        """
        if target.rstrip().endswith("]"):
            raise ValueError("a position [n] is only allowed on plan-execution and task-path anchors")
        return target, None, None

    def warnings(self, inv: Invariant, sites: list[Site], where: str) -> list[str]:
        """What is valid but can never match in the plans whose tasks are ``sites``
        (``where`` names them, e.g. ``the plans of set_table.yaml``); ``[]`` if nothing."""
        return []

    def check_target(self, target: str | None, plans: Mapping[str, Any],
                     primitives: Mapping[str, PrimitiveSpec]) -> str | None:
        """The error message if ``target`` names nothing of the plan library and the
        world (checked when the spec is loaded with a library), else ``None``."""
        return None

    def variables(self, target: str | None, plans: Mapping[str, Any] | None,
                  primitives: Mapping[str, PrimitiveSpec] | None) -> frozenset[str] | None:
        """The variable names a ``local`` of a task anchored to ``target`` may read, or
        ``None`` if that cannot be known statically."""
        return None

    def index(self, node: _Node, parent: _Node | None, into: _Families) -> None:
        """File ``node`` (its parent node is ``parent``) where task events find it."""
        raise NotImplementedError


class _Families:
    """The mutable lists :meth:`Anchor.index` fills; frozen into an :class:`AnchorIndex`."""

    __slots__ = ("by_label", "by_name", "path_nodes", "positional", "root_fluent")

    def __init__(self) -> None:
        self.by_name: dict[str, list[_Node]] = {}
        self.by_label: dict[str, list[_Node]] = {}
        self.path_nodes: list[_Node] = []
        self.positional: list[_Node] = []
        self.root_fluent: list[_Node] = []

    def freeze(self) -> AnchorIndex:
        """The index, with tuples for the hot path."""
        idx = AnchorIndex()
        idx.by_name = {k: tuple(v) for k, v in self.by_name.items()}
        idx.by_label = {k: tuple(v) for k, v in self.by_label.items()}
        idx.path_nodes = tuple(self.path_nodes)
        idx.positional = tuple(self.positional)
        idx.root_fluent = tuple(self.root_fluent)
        return idx


class PlanExecution(Anchor):
    """``plan-execution: NAME``: every task executing plan or primitive ``NAME``;
    ``NAME[n]``: the n-th of them to begin inside each enclosing plan call."""

    kind = AnchorKind.PLAN_EXECUTION
    key = "plan-execution"
    task_kinds = frozenset(PLANLIKE)

    def parse(self, target: str) -> tuple[str, re.Pattern[str] | None, int | None]:
        """The name; with a position, also a pattern of every path that ends in it."""
        name, position = split_position(target)
        if position is None:
            return target, None, None
        if SEP in name or any(c in name for c in "*?"):
            raise ValueError("plan-execution names one plan or primitive; a pattern is a task-path anchor")
        return name, re.compile(r"(?:/[^/]+)*/" + re.escape(name) + r"\Z"), position

    def warnings(self, inv: Invariant, sites: list[Site], where: str) -> list[str]:
        """A name no task of ``where`` has, or a position no plan call reaches."""
        tail = SEP + (inv.target or "")
        if not any(s.kind in PLANLIKE and s.path.endswith(tail) for s in sites):
            return [f"plan-execution {inv.written!r}: no plan or primitive of that name is run by {where}; "
                    "it records nothing in their runs"]
        if inv.position is None or inv.path_regex is None:
            return []
        if position_reachable(sites, inv.path_regex, inv.position, self.task_kinds):
            return []
        return [_unreached(self.key, inv, where)]

    def check_target(self, target: str | None, plans: Mapping[str, Any],
                     primitives: Mapping[str, PrimitiveSpec]) -> str | None:
        """Unknown unless ``target`` is a plan of the library or a primitive of the world."""
        if target in plans or target in primitives:
            return None
        known = ", ".join(sorted([*plans, *primitives])) or "none"
        return f"plan-execution: unknown plan or primitive {target!r} (known: {known})"

    def variables(self, target: str | None, plans: Mapping[str, Any] | None,
                  primitives: Mapping[str, PrimitiveSpec] | None) -> frozenset[str] | None:
        """A primitive's parameters, or a plan's variables (parameters and locals)."""
        # a primitive's locals are its parameters, known from the world alone (no plan
        # may be named like a primitive), so they are checked with or without plans
        if primitives is not None and target in primitives:
            return frozenset(primitives[target].params)  # type: ignore[index]
        if plans is None:
            return None
        plan = plans.get(target)  # type: ignore[arg-type]
        if plan is not None:
            variables = getattr(plan, "variables", None)
            return frozenset(variables) if variables is not None else None
        return None

    def index(self, node: _Node, parent: _Node | None, into: _Families) -> None:
        """By the task's name; a positional one among the counted nodes."""
        if node.position is not None:
            into.positional.append(node)
        else:
            into.by_name.setdefault(node.target or "", []).append(node)


class TaskLabel(Anchor):
    """``task-label: LABEL``: every task with that label."""

    kind = AnchorKind.TASK_LABEL
    key = "task-label"

    def index(self, node: _Node, parent: _Node | None, into: _Families) -> None:
        """By the task's label."""
        into.by_label.setdefault(node.target or "", []).append(node)


class TaskPath(Anchor):
    """``task-path: PATTERN``: every task whose path matches the glob; ``PATTERN[n]``:
    the n-th of them to begin inside each enclosing plan call."""

    kind = AnchorKind.TASK_PATH
    key = "task-path"

    def parse(self, target: str) -> tuple[str, re.Pattern[str] | None, int | None]:
        """The glob, compiled (:func:`roll_cli.plan.paths.compile_task_path`), and its
        position. A construct's keyword in the middle (``/set-the-table/par/pick-up``)
        is an error: the tasks inside a construct have the enclosing plan's path."""
        glob, position = split_position(target)
        regex = compile_task_path(glob)
        constructs = construct_segments(glob)
        if constructs:
            c = constructs[0]
            raise ValueError(f"{c!r} is a construct, not a plan: the tasks inside a {c} have the path of "
                             f"the enclosing plan call, so no path has a segment {c!r} before its last; "
                             f"drop the segment")
        return glob, regex, position

    def warnings(self, inv: Invariant, sites: list[Site], where: str) -> list[str]:
        """A pattern no task of ``where`` has, or a position no plan call reaches."""
        regex = inv.path_regex
        if regex is None:
            return []
        if not any(regex.match(s.path) for s in sites):
            return [f"task-path {inv.written!r} matches no task of {where} (a path is made of plan and "
                    "primitive names: /set-the-table/fetch/go-to/navigate); it records nothing in their runs"]
        if inv.position is not None and not position_reachable(sites, regex, inv.position):
            return [_unreached(self.key, inv, where)]
        return []

    def index(self, node: _Node, parent: _Node | None, into: _Families) -> None:
        """In the list of patterns tried on every task (a positional one among the
        counted nodes)."""
        if node.position is not None:
            into.positional.append(node)
        else:
            into.path_nodes.append(node)


class Fluent(Anchor):
    """``fluent: CONDITION`` alone: while the condition holds (no task)."""

    kind = AnchorKind.FLUENT

    def index(self, node: _Node, parent: _Node | None, into: _Families) -> None:
        """A root is watched from the run's begin, a child from each begin of its parent."""
        if parent is None:
            into.root_fluent.append(node)
        else:
            parent.fluent_children.append(node)


def _unreached(key: str | None, inv: Invariant, where: str) -> str:
    return (f"{key} {inv.written!r}: no plan call of {where} begins {inv.position} tasks matching "
            f"{inv.target!r} (count the calls in the plan); it records nothing in their runs")


#: Every anchor kind's behaviour, by kind.
ANCHORS: Mapping[AnchorKind, Anchor] = {a.kind: a for a in (PlanExecution(), TaskLabel(), TaskPath(), Fluent())}
#: The program anchors, in the order the invariant's keys are read.
PROGRAM_ANCHORS: tuple[Anchor, ...] = tuple(a for a in ANCHORS.values() if a.key is not None)
