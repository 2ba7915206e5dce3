"""The automata runtime: a :class:`PlanListener` that runs experience automata beside a plan.

Each automaton node is indexed by its anchor (plan name, label, path pattern, fluent
condition), so a task event that matches no automaton costs two dictionary lookups and
a few attribute reads. Activations are the automata's states: one per matching task (a
program anchor), per interval in which a fluent condition holds (a fluent anchor), or
both at once (a combined anchor). Each activation yields one
:class:`~roll_cli.core.records.Experience`. The index is built by the anchor kinds
(:mod:`roll_cli.automata.anchors`); nodes, activations and watches are the records of
:mod:`roll_cli.automata.state`.

Semantics (the contract the tests check; see ``docs/automata.md``):

* A root program-anchored automaton activates for every task it matches. A child is
  active only inside an activation of its parent: a program-anchored child only for
  tasks in the subtree of the parent's task (the nearest enclosing parent activation is
  its parent), a fluent-anchored child while the parent is active and the condition
  holds.
* A combined anchor (program + ``fluent``) is active while the task runs and the
  condition holds; it can activate several times during one task.
* Fluent conditions are evaluated when the anchoring task or parent activation begins
  (if fluents are readable) and after every tick; an activation begins or ends at the
  first evaluation that sees the edge.
* A guard is evaluated at each would-be begin; when false, that activation does not
  count: no experience, no occurrence number, no children.
* A positional anchor (``place-object/go-to[2]``) matches the n-th task the rest of it
  matches among those begun in the same enclosing plan call (the run, for the root).
  Every matching task counts, activated or not (parent, guard); a repeated one counts
  again. Only a spec with one swaps in the counting hooks (``_begin_counting``).
* Interval data is sampled at the begin event (seq 0), then at the first tick at or
  after each multiple of ``1/rate`` since the begin (seq 1, 2, ...). A rate above the
  tick rate gives one sample per tick.
* End order is innermost first. A parent that ends first ends its active children at
  the same time: a task-anchored child is then ``cancelled``, a fluent child
  ``succeeded``. An activation ended by its fluent condition is ``succeeded``; one ended
  by its task has the task's status and failure class. Activations still active when
  the run ends are ``cancelled`` at the run's end time (with end data recorded);
  :meth:`AutomataListener.experiences` called before the run ended reports them with
  ``t_end = None`` and no end data.
* A datum whose expression fails at run time, or gives a number that is not finite
  (inf, nan; also a pose's coordinate), is recorded with value ``None`` and an
  :class:`AutomatonError` is appended to :attr:`AutomataListener.errors` — the first
  error of each (spec, automaton, datum, event) only, later ones are counted in
  :attr:`AutomataListener.error_counts`, so memory stays bounded; a failing
  guard counts as false and a failing condition as not holding (reported once per
  watch). The plan is never disturbed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from roll_cli.core.enums import DataEvent, TaskKind, TaskStatus
from roll_cli.core.records import (
    EMPTY,
    Datum,
    Experience,
    FluentReader,
    RunInfo,
    RunSummary,
    TaskBegan,
    TaskEnded,
    TaskInfo,
    Tick,
)
from roll_cli.expr import Compiled, Function
from roll_cli.plan.listener import PlanListener

from .anchors import _Families
from .spec import AutomatonSpec, ExperienceSpec, recompile
from .state import AutomatonError, _Activation, _check_number, _Node, _Watch, snapshot

_PLAN, _PRIMITIVE = TaskKind.PLAN, TaskKind.PRIMITIVE

#: Slack when comparing simulated times (float accumulation of dt).
EPS = 1e-9

__all__ = ["EPS", "AutomataListener", "AutomatonError", "snapshot"]


class AutomataListener(PlanListener):
    """Runs experience automata beside a plan and collects their experiences.

    A :class:`~roll_cli.core.recording.Recorder`: :meth:`reset`, :meth:`experiences`,
    :meth:`error_lines`. It records only; the stage writes what it recorded.

    Args:
        specs: The loaded experience specs (:func:`load_experience_spec`).
        functions: The world's (and learned) functions the specs' expressions call. The
            expressions are compiled again against them here.
        fluents: Read access to the world's fluents for events before the first tick
            (task begins at time 0). After each tick the tick's reader is used.

    Raises:
        SpecError: a spec calls a function that ``functions`` does not provide.
    """

    def __init__(self, specs: Sequence[ExperienceSpec], *,
                 functions: Mapping[str, Function] | None = None,
                 fluents: FluentReader | None = None) -> None:
        self.specs = tuple(specs)
        self.nodes: list[_Node] = []
        families = _Families()
        for loaded in self.specs:
            exp = recompile(loaded, functions)  # the same tree, its expressions bound to `functions`

            def add(a: AutomatonSpec, parent: _Node | None, exp: ExperienceSpec = exp) -> None:
                node = _Node(a, exp, len(self.nodes), parent)
                self.nodes.append(node)
                if parent is not None:
                    parent.children.append(node)
                a.invariant.anchor.index(node, parent, families)
                for c in a.children:
                    add(c, node)

            for root in exp.automata:
                add(root, None)
        self._index = index = families.freeze()
        self._by_name = index.by_name
        self._path_nodes = index.path_nodes
        self._positional = index.positional
        self._root_fluent = index.root_fluent
        if self._positional:  # only then does a task begin cost the counting
            self.on_task_begin = self._begin_counting  # type: ignore[method-assign]
            self.on_task_end = self._end_counting  # type: ignore[method-assign]
        self._initial_fluents = fluents
        self.errors: list[AutomatonError] = []
        self.error_counts: dict[tuple[str, str, str, DataEvent | None], int] = {}
        self.reset()

    # ------------------------------------------------------------------ public API

    def reset(self) -> None:
        """Forget all activations, experiences and errors: ready for the next run.
        (:meth:`on_run_begin` of a second run does this by itself.)"""
        self.fluents: FluentReader | None = self._initial_fluents
        self.errors = []
        self.error_counts = {}
        self._key = 0
        self._all: list[_Activation] = []
        self._parent_of: dict[int, int | None] = {}
        self._acts_by_task: dict[int, list[_Activation]] = {}
        self._watches_by_task: dict[int, list[_Watch]] = {}
        self._fluent_acts: dict[_Node, list[_Activation]] = {}
        self._watches: list[_Watch] = []
        self._samplers: list[_Activation] = []
        self._next_due = math.inf
        self._root_counts: dict[_Node, int] = {}
        self._call_of: dict[int, int] = {}
        self._nth: dict[int, dict[int, int]] = {}
        self._run_seen = False
        for node in self._root_fluent:
            self._add_watch(node, None, None, EMPTY, 0.0, check=False)

    def experiences(self) -> list[Experience]:
        """All experiences of the current (or last) run, in begin order (by key). Those
        still active are reported with ``t_end = None`` and outcome ``cancelled``."""
        return [a.experience() for a in self._all]

    def error_lines(self) -> tuple[str, ...]:
        """One line per datum (guard, condition) that failed in the last run, with how
        often: ``automaton error: {error}``, plus `` (N times in this run)`` when N > 1
        (the :class:`~roll_cli.core.recording.Recorder` protocol)."""
        counts = self.error_counts
        out: list[str] = []
        for err in self.errors:
            n = counts.get((err.spec, err.automaton, err.datum, err.event), 1)
            out.append(f"automaton error: {err}" + (f" ({n} times in this run)" if n > 1 else ""))
        return tuple(out)

    def active(self) -> list[str]:
        """Paths of the automata active right now, in begin order (for displays)."""
        return [a.node.path for a in self._all if not a.done]

    # ------------------------------------------------------------------ listener hooks

    def on_run_begin(self, run: RunInfo) -> None:
        """Start a run: earlier state is dropped if a run was seen before; root fluent
        anchors are checked at time 0 if fluents are readable.

        Args:
            run: The run's metadata.
        """
        if self._run_seen:
            self.reset()
        self._run_seen = True
        if self.fluents is not None:
            for w in list(self._watches):
                if not w.dead:
                    self._check_watch(w, 0.0)

    def on_task_begin(self, event: TaskBegan) -> None:
        """Activate the automata the task matches (indexed by name, label, path).

        Args:
            event: The task and the live view of its variables.
        """
        task = event.task
        self._parent_of[task.id] = task.parent_id
        named = self._by_name.get(task.name)
        if named is None and task.label is None and not self._path_nodes:
            return
        self._match(event, named)

    def _begin_counting(self, event: TaskBegan) -> None:
        """:meth:`on_task_begin` that also counts, per enclosing plan call, the tasks
        each positional anchor matches."""
        task = event.task
        tid, pid = task.id, task.parent_id
        self._parent_of[tid] = pid
        call_of = self._call_of
        call = call_of.get(pid, 0) if pid is not None else 0  # the enclosing plan call (0: the run)
        kind = task.kind
        call_of[tid] = tid if (kind is _PLAN or kind is _PRIMITIVE) else call
        extra: list[_Node] | None = None
        path = task.path
        for node in self._positional:
            kinds = node.kinds
            if (kinds is None or kind in kinds) and node.regex.match(path):  # type: ignore[union-attr]
                counts = self._nth.get(call)
                if counts is None:
                    counts = self._nth[call] = {}
                n = counts[node.index] = counts.get(node.index, 0) + 1
                if n == node.position:
                    if extra is None:
                        extra = []
                    extra.append(node)
        named = self._by_name.get(task.name)
        if extra is None and named is None and task.label is None and not self._path_nodes:
            return
        self._match(event, named, extra)

    def _end_counting(self, event: TaskEnded) -> None:
        """:meth:`on_task_end`; a plan call's counts go with it."""
        tid = event.task.id
        self._call_of.pop(tid, None)
        self._nth.pop(tid, None)
        AutomataListener.on_task_end(self, event)

    def on_tick(self, event: Tick) -> None:
        """Detect fluent edges and sample interval data that is due; otherwise nothing.

        Args:
            event: The tick, with read access to the fluents.
        """
        self.fluents = event.fluents
        t = event.time
        if self._watches:
            for w in list(self._watches):
                if not w.dead:
                    self._check_watch(w, t)
        if t + EPS >= self._next_due:
            self._sample(t)

    def on_task_end(self, event: TaskEnded) -> None:
        """End the activations anchored to the task (innermost first).

        Args:
            event: The task, its status, failure, result and final variables.
        """
        tid = event.task.id
        self._parent_of.pop(tid, None)
        if self._watches_by_task:
            ws = self._watches_by_task.pop(tid, None)
            if ws:
                for w in reversed(ws):
                    self._drop_watch(w, event.time, event.status, event)
        if self._acts_by_task:
            acts = self._acts_by_task.pop(tid, None)
            if acts:
                for a in reversed(acts):
                    if not a.done:
                        self._end(a, event.time, event.status, event)

    def on_run_end(self, summary: RunSummary) -> None:
        """End everything still active as ``cancelled`` at the run's end time.

        Args:
            summary: The run's outcome.
        """
        t = summary.sim_time
        for a in reversed(self._all):
            if not a.done and a.parent is None:
                self._end(a, t, TaskStatus.CANCELLED, None)
        for w in list(self._watches):
            self._remove_watch(w)

    # ------------------------------------------------------------------ matching

    def _match(self, event: TaskBegan, named: tuple[_Node, ...] | None, extra: list[_Node] | None = None) -> None:
        task = event.task
        cands = self._index.candidates(task, named)
        if extra is not None:
            cands.extend(extra)
        if not cands:
            return
        if len(cands) > 1:
            cands.sort(key=lambda n: n.index)
        t = event.time
        for node in cands:
            parent_act = None
            if node.parent is not None:
                parent_act = self._find_parent(node.parent, task)
                if parent_act is None:
                    continue
            if node.condition is not None:
                w = self._add_watch(node, parent_act, task, event.scope, t, check=False)
                self._watches_by_task.setdefault(task.id, []).append(w)
                if self.fluents is not None:
                    self._check_watch(w, t)
            else:
                self._begin(node, parent_act, task, event.scope, t)

    def _find_parent(self, pnode: _Node, task: TaskInfo) -> _Activation | None:
        """The nearest active activation of ``pnode`` that encloses ``task``."""
        if pnode.program is not None:
            tid: int | None = task.id
            acts_by_task = self._acts_by_task
            parent_of = self._parent_of
            while tid is not None:
                acts = acts_by_task.get(tid)
                if acts:
                    for a in reversed(acts):
                        if a.node is pnode:
                            return a
                tid = parent_of.get(tid)
            return None
        acts = self._fluent_acts.get(pnode)
        if not acts:
            return None
        for a in reversed(acts):
            if a.anchor_tid is None or self._is_ancestor(a.anchor_tid, task.id):
                return a
        return None

    def _is_ancestor(self, anc: int, tid: int | None) -> bool:
        parent_of = self._parent_of
        while tid is not None:
            if tid == anc:
                return True
            tid = parent_of.get(tid)
        return False

    # ------------------------------------------------------------------ activations

    def _begin(self, node: _Node, parent: _Activation | None, task: TaskInfo | None,
               scope: Mapping[str, Any], t: float) -> _Activation | None:
        act = _Activation(self, node, parent, task, scope, t)
        if node.guard is not None:
            try:
                ok = bool(node.guard(act))
            except Exception as exc:  # a failing guard counts as false; the plan goes on
                self._error(node, "guard", None, t, exc)
                return None
            if not ok:
                return None
        counts = parent.counts if parent is not None else self._root_counts
        act.occurrence = counts.get(node, 0)
        counts[node] = act.occurrence + 1
        self._key += 1
        act.key = self._key
        if task is not None:
            act.anchor_tid = task.id
            self._acts_by_task.setdefault(task.id, []).append(act)
        else:
            act.anchor_tid = parent.anchor_tid if parent is not None else None
            self._fluent_acts.setdefault(node, []).append(act)
        if parent is not None:
            parent.children.append(act)
        self._all.append(act)
        data = act.data
        for name, expr in node.begin:
            v = self._eval(act, name, expr, DataEvent.BEGIN, t)
            act.begin_values[name] = v
            data.append(Datum(name, DataEvent.BEGIN, t, v, 0))
        if node.interval:
            self._record_sample(act, t)
            act.next_sample = t + node.period
            self._samplers.append(act)
            if act.next_sample < self._next_due:
                self._next_due = act.next_sample
        for child in node.fluent_children:
            self._add_watch(child, act, None, EMPTY, t, check=self.fluents is not None)
        return act

    def _end(self, act: _Activation, t: float, outcome: TaskStatus, event: TaskEnded | None) -> None:
        # children first, innermost first
        while act.children:
            child = act.children[-1]
            cut = TaskStatus.CANCELLED if child.task is not None else TaskStatus.SUCCEEDED
            self._end(child, t, cut, None)
        for w in list(act.watches):
            self._remove_watch(w)
        act.t_end = t
        act.outcome = outcome
        if event is not None:
            act.failure_class = event.failure_class
            act.failure_message = event.failure_message
            act.result = event.result
            if event.scope:
                act.scope = event.scope
        for name, expr in act.node.end:
            act.data.append(Datum(name, DataEvent.END, t, self._eval(act, name, expr, DataEvent.END, t), 0))
        act.done = True
        parent = act.parent
        if parent is not None:
            parent.children.remove(act)
        if act.task is not None:
            lst = self._acts_by_task.get(act.task.id)
            if lst is not None and act in lst:
                lst.remove(act)
                if not lst:
                    del self._acts_by_task[act.task.id]
        else:
            lst = self._fluent_acts.get(act.node)
            if lst is not None and act in lst:
                lst.remove(act)
        if act.node.interval:
            self._samplers.remove(act)
            if not self._samplers:
                self._next_due = math.inf
        if act.watch is not None:
            act.watch.active = None

    # ------------------------------------------------------------------ fluent watches

    def _add_watch(self, node: _Node, parent: _Activation | None, task: TaskInfo | None,
                   scope: Mapping[str, Any], t: float, *, check: bool) -> _Watch:
        w = _Watch(self, node, parent, task, scope)
        self._watches.append(w)
        if parent is not None:
            parent.watches.append(w)
        if check:
            self._check_watch(w, t)
        return w

    def _check_watch(self, w: _Watch, t: float) -> None:
        cond = w.node.condition
        assert cond is not None
        try:
            holds = bool(cond(w))
        except Exception as exc:  # a failing condition does not hold; reported once per watch
            if not w.reported:
                w.reported = True
                self._error(w.node, "invariant", None, t, exc)
            holds = False
        if holds and not w.holding:
            act = self._begin(w.node, w.parent, w.task, w.scope, t)
            if act is not None:
                act.watch = w
                w.active = act
        elif w.holding and not holds and w.active is not None:
            self._end(w.active, t, TaskStatus.SUCCEEDED, None)
        w.holding = holds

    def _remove_watch(self, w: _Watch) -> None:
        if w.dead:
            return
        w.dead = True
        self._watches.remove(w)
        if w.parent is not None and w in w.parent.watches:
            w.parent.watches.remove(w)

    def _drop_watch(self, w: _Watch, t: float, status: TaskStatus, event: TaskEnded | None) -> None:
        if w.active is not None and not w.active.done:
            self._end(w.active, t, status, event)
        self._remove_watch(w)

    # ------------------------------------------------------------------ data

    def _sample(self, t: float) -> None:
        nxt = math.inf
        for a in self._samplers:
            if t + EPS >= a.next_sample:
                self._record_sample(a, t)
                period = a.node.period
                k = math.floor((t - a.t_begin) / period + EPS) + 1
                a.next_sample = a.t_begin + k * period
            if a.next_sample < nxt:
                nxt = a.next_sample
        self._next_due = nxt

    def _record_sample(self, act: _Activation, t: float) -> None:
        seq = act.seq
        for name, expr in act.node.interval:
            act.data.append(Datum(name, DataEvent.INTERVAL, t,
                                  self._eval(act, name, expr, DataEvent.INTERVAL, t), seq))
        act.seq = seq + 1

    def _eval(self, act: _Activation, name: str, expr: Compiled, event: DataEvent, t: float) -> Any:
        try:
            v = expr(act)
            if type(v) is float and v - v == 0.0:  # a finite number: the common case
                return v
            return snapshot(_check_number(v))
        except Exception as exc:  # recorded as None with an error note; never breaks the plan
            self._error(act.node, name, event, t, exc)
            return None

    def _error(self, node: _Node, datum: str, event: DataEvent | None, t: float, exc: Exception) -> None:
        key = (node.file, node.path, datum, event)
        n = self.error_counts.get(key)
        if n is not None:  # the first error of each datum is kept, later ones counted
            self.error_counts[key] = n + 1
            return
        self.error_counts[key] = 1
        msg = getattr(exc, "message", None) or f"{type(exc).__name__}: {exc}"
        self.errors.append(AutomatonError(node.file, node.path, datum, event, t, msg))
