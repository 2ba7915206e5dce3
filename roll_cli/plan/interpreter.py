"""The instrumented plan interpreter: cooperative tasks on the simulation clock.

Every task is a Python generator. A generator *yields* when its task has to wait for the
simulation (a running primitive, ``wait``, ``wait-for``); it *returns* its internal task
object when the task has ended. Sequential constructs delegate with ``yield from``;
``par`` and ``pursue`` advance their branch generators themselves, left to right. One
control tick is: advance the root generator (and so every runnable task, depth first,
branches left to right) until every task waits, then ``world.step()``, then ``on_tick``.

Failures inside a task are the private exception :class:`_Failure`, caught by the task's
own wrapper (:meth:`Interpreter._run`), which ends the task FAILED; its parent sees the
failed child and fails in turn unless it handles the failure (try-in-order,
with-retry). Cancellation is ``generator.close()``: ``GeneratorExit`` reaches the
innermost waiting task first, so cancelled tasks end children first. A run-wide abort
(timeout, task limit) is :class:`_Abort`, thrown into the innermost waiting task.

Length: this module is longer than the ~500 lines of the rule on purpose. It is the
interpreter's hot loop: the task wrapper (:meth:`Interpreter._run`), the begin and end
of tasks that publish events, and the handler of each construct call each other on
every task and tick, share the private control-flow exceptions and the module's
constants bound as globals (``_SUCCEEDED``, ...), and are measured together
(``python -m benchmarks.interpreter_bench``). Split off already: the AST
(:mod:`roll_cli.plan.ast`, where a construct declares its sub-steps), loading
(:mod:`roll_cli.plan.parser`), the built-in functions and frames
(:mod:`roll_cli.plan.builtins`), task paths (:mod:`roll_cli.plan.paths`).
"""

from __future__ import annotations

import random
from collections.abc import Callable, Collection, Generator, Mapping, Sequence
from dataclasses import replace
from types import MappingProxyType
from typing import Any

from roll_cli.core.enums import SEP, ActionStatus, FailureClass, RunStatus, TaskKind, TaskStatus
from roll_cli.core.errors import EvaluationError, SpecError
from roll_cli.core.records import (
    EMPTY,
    RunInfo,
    RunSummary,
    TaskBegan,
    TaskEnded,
    TaskInfo,
    TaskRecord,
    Tick,
    VariableSet,
)
from roll_cli.expr.compiler import Compiled, Function
from roll_cli.plan import ast
from roll_cli.plan.builtins import Frame, RunContext
from roll_cli.plan.listener import PlanListener
from roll_cli.plan.parser import PlanLibrary
from roll_cli.world.base import World

#: Deepest nesting of plan calls (recursion is allowed but bounded).
MAX_PLAN_DEPTH = 64
#: Default ``max_tasks``: most tasks one run may begin.
MAX_TASKS = 100_000
#: Failure class of a plan call nested deeper than :data:`MAX_PLAN_DEPTH`.
RECURSION_LIMIT = "recursion-limit"
#: Failure class of a run that began more than ``max_tasks`` tasks.
TASK_LIMIT = "task-limit"
#: Failure class of a task cancelled because the interpreter or world raised an error.
INTERNAL_ERROR = "internal-error"
#: Slack for comparisons of simulated times.
EPS = 1e-9

_SUCCEEDED = TaskStatus.SUCCEEDED
_FAILED = TaskStatus.FAILED
_CANCELLED = TaskStatus.CANCELLED
_RUNNING = ActionStatus.RUNNING
_A_FAILED = ActionStatus.FAILED
_PLAN = TaskKind.PLAN
_PRIMITIVE = TaskKind.PRIMITIVE
_EXPRESSION_ERROR = str(FailureClass.EXPRESSION_ERROR)

TaskGen = Generator[None, None, Any]


class _Failure(Exception):
    """A task failed (internal control flow; never leaves the interpreter)."""

    def __init__(self, cls: str, msg: str | None) -> None:
        self.cls = cls
        self.msg = msg


class _Return(Exception):
    """``return`` unwinds to the enclosing plan (internal control flow)."""

    def __init__(self, value: Any) -> None:
        self.value = value


class _Abort(Exception):
    """The whole run is aborted (timeout, task limit); every open task is cancelled."""

    def __init__(self, cls: str, msg: str) -> None:
        self.cls = cls
        self.msg = msg


class _Task:
    """Mutable bookkeeping of one task; published as TaskInfo, stored as TaskRecord."""

    __slots__ = ("args", "depth", "fclass", "file", "fmsg", "frame", "id", "info", "kind", "label", "name",
                 "parent_id", "path", "prefix", "result", "status", "t_begin", "t_end")

    def record(self) -> TaskRecord:
        frame = self.frame
        if frame is None:
            local_vars: Mapping[str, Any] = EMPTY
        else:  # a plan call: the variables it bound, and parameters it assigned (`set`)
            args = self.args
            local_vars = MappingProxyType({k: v for k, v in frame.items() if k not in args or v is not args[k]})
        return TaskRecord(self.id, self.parent_id, self.path, self.kind, self.name, self.label,
                          self.args, self.status, self.fclass, self.fmsg, self.t_begin, self.t_end,
                          self.result, local_vars)


def _ev(c: Compiled, frame: Frame) -> Any:
    """Evaluate a compiled expression; errors become a task failure naming file and line."""
    try:
        return c.fn(frame)
    except EvaluationError as exc:
        cls = getattr(exc, "failure_class", None) or _EXPRESSION_ERROR
        msg = str(exc) if exc.file else f"{c.file}:{c.line}: in expression {c.source!r}: {exc.message}"
        raise _Failure(str(cls), msg) from None
    except Exception as exc:
        raise _Failure(_EXPRESSION_ERROR, f"{c.file}:{c.line}: in expression {c.source!r}: "
                                          f"{type(exc).__name__}: {exc}") from None


def _overrides(listener: Any, hook: str) -> Callable[[Any], None] | None:
    method = getattr(listener, hook, None)
    if method is None:
        return None
    if getattr(method, "__func__", None) is getattr(PlanListener, hook):
        return None
    return method  # type: ignore[no-any-return]


_HOOKS = ("on_run_begin", "on_task_begin", "on_variable", "on_tick", "on_task_end", "on_run_end")


def check_against_world(library: PlanLibrary, *, functions: Collection[str], fluent_names: Collection[str],
                        primitives: Collection[str], world_name: str) -> None:
    """Check a plan library against what a world (and the caller) supply: every function
    the plans call, every literal ``fluent("name")`` they read, every primitive they call.

    The interpreter runs this when it is built; ``roll spec validate`` runs it against the
    default kitchen's interface without running anything.

    Raises:
        SpecError: the first unknown function, fluent or primitive, with file and line.
    """
    missing = sorted(set(library.functions) - set(functions))
    if missing:
        for c in library.expressions:
            for name, _ in c.calls:
                if name in missing:
                    raise SpecError(f"function {name!r} is used by the plans but neither the world nor "
                                    "the caller supplies it", file=c.file, line=c.line)
    for c in library.expressions:
        for name, lit in c.calls:
            if name == "fluent" and isinstance(lit, str) and lit not in fluent_names:
                raise SpecError(f"unknown fluent {lit!r} (the world {world_name!r} has: "
                                f"{', '.join(sorted(fluent_names))})", file=c.file, line=c.line)
    for plan in library.plans.values():
        for s in ast.walk_steps(plan.body):
            if isinstance(s, ast.CallPrimitive) and s.name not in primitives:
                raise SpecError(f"primitive {s.name!r} is not offered by the world {world_name!r} "
                                f"(it has: {', '.join(sorted(primitives))})", file=s.file, line=s.line)


class Interpreter:
    """Runs plans of a library in a world, publishing events to listeners.

    One interpreter runs one plan at a time (it is not re-entrant); create it once and
    call :meth:`run` for each run.

    Args:
        library: The loaded plans.
        world: The world to act in.
        listeners: Observers of the runs (experience automata, recorders, displays).
        functions: Functions the plans may call beyond the stdlib, the interpreter's own
            and the world's (for example learned functions); they override the world's
            functions of the same name.
        max_sim_time: A run that lasts longer (simulated seconds) fails with ``timeout``.
        max_tasks: A run that begins more tasks fails with ``task-limit`` (guards against
            loops that never wait). The default, :data:`MAX_TASKS`, keeps such a run
            under a few seconds and a few hundred MB (1,000,000 took 45 s and 1.9 GB).

    Raises:
        SpecError: the plans use a function nobody supplies, a fluent the world does not
            have, or a primitive the world does not offer (with file and line).
    """

    def __init__(self, library: PlanLibrary, world: World, *, listeners: Sequence[PlanListener] = (),
                 functions: Mapping[str, Function] | None = None, max_sim_time: float = 3600.0,
                 max_tasks: int = MAX_TASKS) -> None:
        self.library = library
        self.world = world
        self.listeners: tuple[PlanListener, ...] = tuple(listeners)
        self.max_sim_time = float(max_sim_time)
        self.max_tasks = int(max_tasks)
        fns: dict[str, Function] = dict(world.functions())
        fns.update(functions or {})
        self._fns = fns
        self._plans = library.plans
        self._check_world()
        self._prim_defaults: dict[str, Mapping[str, Any]] = {
            n: spec.defaults for n, spec in world.primitives().items()}
        self._handlers: dict[TaskKind, Callable[[Any, _Task, Frame], TaskGen]] = {
            TaskKind.PLAN: self._h_plan,
            TaskKind.PRIMITIVE: self._h_primitive,
            TaskKind.SEQ: self._h_seq,
            TaskKind.PAR: self._h_par,
            TaskKind.PURSUE: self._h_pursue,
            TaskKind.TRY_IN_ORDER: self._h_try,
            TaskKind.WITH_RETRY: self._h_retry,
            TaskKind.IF: self._h_if,
            TaskKind.LOOP: self._h_loop,
            TaskKind.FOR_EACH: self._h_for_each,
            TaskKind.WAIT_FOR: self._h_wait_for,
            TaskKind.WAIT: self._h_wait,
        }
        self._immediate: dict[TaskKind, Callable[[Any, _Task, Frame], Any]] = {
            TaskKind.LET: self._h_let,
            TaskKind.SET: self._h_set,
            TaskKind.FAIL: self._h_fail,
            TaskKind.CALL: self._h_call,
        }
        self._reset_run_state()

    # ------------------------------------------------------------------ checks
    def _check_world(self) -> None:
        check_against_world(self.library, functions=self._fns.keys(), fluent_names=self.world.fluent_names(),
                            primitives=self.world.primitives(), world_name=self.world.name)

    def _reset_run_state(self) -> None:
        self._tasks: list[_Task] = []
        self._errors: list[str] = []
        self._cancel: tuple[str | None, str | None] = (None, None)
        self._live: list[Any] = []
        self._h_run_begin: tuple[Callable[[Any], None], ...] = ()
        self._h_begin: tuple[Callable[[Any], None], ...] = ()
        self._h_var: tuple[Callable[[Any], None], ...] = ()
        self._h_tick: tuple[Callable[[Any], None], ...] = ()
        self._h_end: tuple[Callable[[Any], None], ...] = ()
        self._h_run_end: tuple[Callable[[Any], None], ...] = ()
        self._need_info = False

    # --------------------------------------------------------------- listeners
    def _attach(self, listeners: Sequence[Any]) -> None:
        self._live = list(listeners)
        self._rebuild_hooks()

    def _rebuild_hooks(self) -> None:
        lists: dict[str, list[Callable[[Any], None]]] = {h: [] for h in _HOOKS}
        for listener in self._live:
            for h in _HOOKS:
                m = _overrides(listener, h)
                if m is not None:
                    lists[h].append(m)
        self._h_run_begin = tuple(lists["on_run_begin"])
        self._h_begin = tuple(lists["on_task_begin"])
        self._h_var = tuple(lists["on_variable"])
        self._h_tick = tuple(lists["on_tick"])
        self._h_end = tuple(lists["on_task_end"])
        self._h_run_end = tuple(lists["on_run_end"])
        self._need_info = bool(self._h_begin or self._h_end or self._h_var)

    def _listener_failed(self, method: Callable[[Any], None], exc: Exception) -> None:
        listener = getattr(method, "__self__", method)
        hook = getattr(method, "__name__", "?")
        self._errors.append(f"{type(listener).__name__}.{hook} raised {type(exc).__name__}: {exc}; "
                            "the listener was detached")
        self._live = [x for x in self._live if x is not listener]
        self._rebuild_hooks()

    def _publish(self, hooks: tuple[Callable[[Any], None], ...], event: Any) -> None:
        for m in hooks:
            try:
                m(event)
            except Exception as exc:
                self._listener_failed(m, exc)

    # ------------------------------------------------------------------ tasks
    def _begin(self, kind: TaskKind, name: str, label: str | None, parent: _Task | None,
               args: Mapping[str, Any], file: str | None, scope: Mapping[str, Any]) -> _Task:
        tasks = self._tasks
        n = len(tasks) + 1
        if n > self.max_tasks:
            raise _Abort(TASK_LIMIT, f"the run began more than {self.max_tasks} tasks")
        t = _Task()
        t.id = n
        t.kind = kind
        t.name = name
        t.label = label
        t.args = args
        t.file = file
        if parent is None:
            t.parent_id = None
            t.depth = 0
            t.path = SEP + name
        else:
            t.parent_id = parent.id
            t.depth = parent.depth + 1
            t.path = parent.prefix + SEP + name
        t.prefix = t.path if (kind is _PLAN or kind is _PRIMITIVE or parent is None) else parent.prefix  # type: ignore[union-attr]
        t.t_begin = self.world.time
        t.t_end = None
        t.status = TaskStatus.RUNNING
        t.fclass = t.fmsg = t.result = t.frame = None
        tasks.append(t)
        if self._need_info:
            t.info = TaskInfo(n, t.parent_id, t.path, kind, name, label, args, t.depth, file)
            if self._h_begin:
                self._publish(self._h_begin, TaskBegan(t.info, t.t_begin, scope))
        else:
            t.info = None
        return t

    def _end(self, t: _Task, status: TaskStatus, fclass: str | None, fmsg: str | None, result: Any,
             scope: Mapping[str, Any]) -> None:
        t.status = status
        t.fclass = fclass
        t.fmsg = fmsg
        t.result = result
        t.t_end = now = self.world.time
        if self._h_end and t.info is not None:
            self._publish(self._h_end, TaskEnded(t.info, now, status, fclass, fmsg, result, scope))

    def _bind(self, frame: Frame, name: str, value: Any) -> None:
        new = name not in frame
        frame[name] = value
        if self._h_var:
            owner = frame.owner
            if owner is not None and owner.info is not None:
                self._publish(self._h_var, VariableSet(owner.info, name, value, self.world.time, new))

    def _new_frame(self, plan: ast.PlanDef, args: dict[str, Any], depth: int) -> Frame:
        frame = Frame(self._ctx, None, depth)
        frame.update(args)
        for p in plan.params:
            if p not in args:
                value = _ev(plan.defaults[p], frame)
                frame[p] = value
                args[p] = value
        if self._need_info:
            frame.proxy = MappingProxyType(frame)
        return frame

    def _run(self, step: ast.Step, parent: _Task | None, frame: Frame | None,
             preset: dict[str, Any] | None = None) -> TaskGen:
        """Run one step as a task: begin it, run its handler, end it. Returns the task."""
        if type(step) is ast.Return:
            raise _Return(_ev(step.value, frame))  # type: ignore[arg-type, attr-defined]
        kind = step.kind
        pre: _Failure | None = None
        args: Mapping[str, Any] = EMPTY
        run_frame = frame
        if kind is _PLAN:
            plan = self._plans[step.name]  # type: ignore[attr-defined]
            name, file = plan.name, plan.file
            depth = 0 if frame is None else frame.depth + 1
            vals: dict[str, Any] = {}
            try:
                if preset is not None:
                    vals = dict(preset)
                else:
                    for a, c in step.args:  # type: ignore[attr-defined]
                        vals[a] = _ev(c, frame)  # type: ignore[arg-type]
                if depth >= MAX_PLAN_DEPTH:
                    raise _Failure(RECURSION_LIMIT, f"plan calls are nested deeper than {MAX_PLAN_DEPTH} "
                                                    f"(calling {name!r} at {step.file}:{step.line})")
                run_frame = self._new_frame(plan, vals, depth)
            except _Failure as f:
                pre = f
                run_frame = Frame(self._ctx, None, depth)
                run_frame.proxy = MappingProxyType(run_frame)
            args = MappingProxyType(vals)
            scope = run_frame.proxy
        elif kind is _PRIMITIVE:
            name, file = step.name, step.file  # type: ignore[attr-defined]
            vals = dict(self._prim_defaults[name])
            try:
                for a, c in step.args:  # type: ignore[attr-defined]
                    vals[a] = _ev(c, frame)  # type: ignore[arg-type]
            except _Failure as f:
                pre = f
            args = scope = MappingProxyType(vals)
        else:
            name, file = kind.value, step.file
            scope = frame.proxy  # type: ignore[union-attr]
        if scope is None:
            scope = EMPTY
        task = self._begin(kind, name, step.label, parent, args, file, scope)
        if kind is _PLAN:
            run_frame.owner = task  # type: ignore[union-attr]
            task.frame = run_frame
        if pre is not None:
            self._end(task, _FAILED, pre.cls, pre.msg, None, scope)
            return task
        try:
            imm = self._immediate.get(kind)
            if imm is not None:
                result = imm(step, task, run_frame)  # type: ignore[arg-type]
            else:
                result = yield from self._handlers[kind](step, task, run_frame)  # type: ignore[arg-type]
        except _Failure as f:
            self._end(task, _FAILED, f.cls, f.msg, None, scope)
            return task
        except _Return:
            self._end(task, _SUCCEEDED, None, None, None, scope)
            raise
        except GeneratorExit:
            cls, msg = self._cancel
            self._end(task, _CANCELLED, cls, msg, None, scope)
            raise
        except _Abort as a:
            self._end(task, _CANCELLED, a.cls, a.msg, None, scope)
            raise
        except BaseException as exc:
            self._end(task, _CANCELLED, INTERNAL_ERROR, f"{type(exc).__name__}: {exc}", None, scope)
            raise
        self._end(task, _SUCCEEDED, None, None, result, scope)
        if step.bind is not None and frame is not None:
            self._bind(frame, step.bind, result)
        return task

    def _run_now(self, step: ast.Step, parent: _Task, frame: Frame) -> _Task:
        """Run a step that never waits (let, set, fail, call) without a generator."""
        kind = step.kind
        scope = frame.proxy
        if scope is None:
            scope = EMPTY
        task = self._begin(kind, kind.value, step.label, parent, EMPTY, step.file, scope)
        try:
            result = self._immediate[kind](step, task, frame)
        except _Failure as f:
            self._end(task, _FAILED, f.cls, f.msg, None, scope)
            return task
        except BaseException as exc:
            self._end(task, _CANCELLED, INTERNAL_ERROR, f"{type(exc).__name__}: {exc}", None, scope)
            raise
        self._end(task, _SUCCEEDED, None, None, result, scope)
        if step.bind is not None:
            self._bind(frame, step.bind, result)
        return task

    def _body(self, steps: tuple[ast.Step, ...], task: _Task, frame: Frame) -> TaskGen:
        result = None
        immediate = self._immediate
        for s in steps:
            if s.kind in immediate:
                t = self._run_now(s, task, frame)
            else:
                t = yield from self._run(s, task, frame)
            if t.status is not _SUCCEEDED:
                raise _Failure(t.fclass, t.fmsg)
            result = t.result
        return result

    def _reason(self, exc: BaseException) -> tuple[str | None, str | None]:
        if isinstance(exc, GeneratorExit):
            return self._cancel
        if isinstance(exc, _Abort):
            return exc.cls, exc.msg
        if isinstance(exc, _Return | _Failure):
            return None, None
        return INTERNAL_ERROR, f"{type(exc).__name__}: {exc}"

    def _cancel_all(self, gens: dict[int, TaskGen], reason: tuple[str | None, str | None]) -> None:
        saved = self._cancel
        self._cancel = reason
        try:
            for g in gens.values():
                g.close()
        finally:
            gens.clear()
            self._cancel = saved

    # --------------------------------------------------------------- handlers
    def _h_plan(self, step: ast.CallPlan, task: _Task, frame: Frame) -> TaskGen:
        try:
            yield from self._body(self._plans[task.name].body, task, frame)
        except _Return as r:
            return r.value
        return None

    def _h_primitive(self, step: ast.CallPrimitive, task: _Task, frame: Frame) -> TaskGen:
        action = self.world.start(step.name, task.args)
        try:
            while action.status == _RUNNING:
                yield
        except BaseException:
            if action.status == _RUNNING:
                action.cancel()
            raise
        if action.status == _A_FAILED:
            raise _Failure(str(action.failure_class or FailureClass.USER),
                           action.failure_message or f"{step.name} failed")
        return action.result

    def _h_seq(self, step: ast.Seq, task: _Task, frame: Frame) -> TaskGen:
        return (yield from self._body(step.steps, task, frame))

    def _h_par(self, step: ast.Par, task: _Task, frame: Frame) -> TaskGen:
        gens = {i: self._run(s, task, frame) for i, s in enumerate(step.steps)}
        results: list[Any] = [None] * len(gens)
        try:
            while gens:
                for i in list(gens):
                    try:
                        next(gens[i])
                    except StopIteration as stop:
                        del gens[i]
                        t = stop.value
                        if t.status is not _SUCCEEDED:
                            self._cancel_all(gens, (t.fclass, f"cancelled: a par branch failed ({t.fmsg})"))
                            raise _Failure(t.fclass, t.fmsg) from None
                        results[i] = t.result
                    except BaseException:
                        gens.pop(i, None)
                        raise
                if gens:
                    yield
        except BaseException as exc:
            if gens:
                self._cancel_all(gens, self._reason(exc))
            raise
        return results

    def _h_pursue(self, step: ast.Pursue, task: _Task, frame: Frame) -> TaskGen:
        gens = {i: self._run(s, task, frame) for i, s in enumerate(step.steps)}
        try:
            while True:
                for i in list(gens):
                    try:
                        next(gens[i])
                    except StopIteration as stop:
                        del gens[i]
                        t = stop.value
                        failed = t.status is not _SUCCEEDED
                        self._cancel_all(gens, (t.fclass, f"cancelled: a pursue branch failed ({t.fmsg})")
                                         if failed else (None, None))
                        if failed:
                            raise _Failure(t.fclass, t.fmsg) from None
                        return t.result
                    except BaseException:
                        gens.pop(i, None)
                        raise
                yield
        except BaseException as exc:
            if gens:
                self._cancel_all(gens, self._reason(exc))
            raise

    def _h_try(self, step: ast.TryInOrder, task: _Task, frame: Frame) -> TaskGen:
        last: _Task | None = None
        for s in step.steps:
            t = yield from self._run(s, task, frame)
            if t.status is _SUCCEEDED:
                return t.result
            last = t
        assert last is not None
        raise _Failure(last.fclass, last.fmsg)

    def _h_retry(self, step: ast.WithRetry, task: _Task, frame: Frame) -> TaskGen:
        last: _Failure | None = None
        for _ in range(step.times + 1):
            try:
                return (yield from self._body(step.body, task, frame))
            except _Failure as f:
                if step.on is not None and f.cls not in step.on:
                    raise
                last = f
        assert last is not None
        raise last

    def _h_if(self, step: ast.If, task: _Task, frame: Frame) -> TaskGen:
        branch = step.then if _ev(step.cond, frame) else step.orelse
        if not branch:
            return None
        return (yield from self._body(branch, task, frame))

    def _h_loop(self, step: ast.Loop, task: _Task, frame: Frame) -> TaskGen:
        n: int | None = None
        if step.times is not None:
            v = _ev(step.times, frame)
            if isinstance(v, bool) or not isinstance(v, int | float) or v != int(v):
                raise _Failure(_EXPRESSION_ERROR, f"{step.file}:{step.line}: loop times must be a whole "
                                                  f"number, got {v!r}")
            n = int(v)
        i = 0
        result = None
        cond = step.cond
        while n is None or i < n:
            if cond is not None and not _ev(cond, frame):
                break
            result = yield from self._body(step.body, task, frame)
            i += 1
        return result

    def _h_for_each(self, step: ast.ForEach, task: _Task, frame: Frame) -> TaskGen:
        items = _ev(step.items, frame)
        if isinstance(items, Mapping):
            items = list(items)
        elif not isinstance(items, list | tuple | range):
            raise _Failure(_EXPRESSION_ERROR, f"{step.file}:{step.line}: for-each needs a list, "
                                              f"got {type(items).__name__}")
        result = None
        for item in list(items):
            self._bind(frame, step.var, item)
            result = yield from self._body(step.body, task, frame)
        return result

    def _h_wait_for(self, step: ast.WaitFor, task: _Task, frame: Frame) -> TaskGen:
        world = self.world
        deadline = None
        if step.timeout is not None:
            v = _ev(step.timeout, frame)
            try:
                deadline = world.time + float(v)
            except (TypeError, ValueError):
                raise _Failure(_EXPRESSION_ERROR, f"{step.file}:{step.line}: timeout must be a number, "
                                                  f"got {v!r}") from None
        cond = step.cond
        while not _ev(cond, frame):
            if deadline is not None and world.time >= deadline - EPS:
                raise _Failure(str(FailureClass.TIMEOUT), f"{step.file}:{step.line}: wait-for "
                                                          f"{cond.source!r} timed out")
            yield
        return None

    def _h_wait(self, step: ast.Wait, task: _Task, frame: Frame) -> TaskGen:
        v = _ev(step.seconds, frame)
        try:
            end = self.world.time + float(v)
        except (TypeError, ValueError):
            raise _Failure(_EXPRESSION_ERROR, f"{step.file}:{step.line}: wait needs a number of seconds, "
                                              f"got {v!r}") from None
        world = self.world
        while world.time < end - EPS:
            yield
        return None

    def _h_let(self, step: ast.Let, task: _Task, frame: Frame) -> Any:
        for name, c in step.bindings:
            self._bind(frame, name, _ev(c, frame))
        return None

    def _h_set(self, step: ast.Set, task: _Task, frame: Frame) -> Any:
        for name, c in step.bindings:
            value = _ev(c, frame)
            if name not in frame:
                raise _Failure(_EXPRESSION_ERROR, f"{step.file}:{step.line}: set: variable {name!r} is "
                                                  "not bound yet (bind it with let first)")
            self._bind(frame, name, value)
        return None

    def _h_fail(self, step: ast.Fail, task: _Task, frame: Frame) -> Any:
        raise _Failure(step.failure_class, step.message or f"{step.file}:{step.line}: fail {step.failure_class}")

    def _h_call(self, step: ast.CallFunction, task: _Task, frame: Frame) -> Any:
        return _ev(step.expr, frame)

    # -------------------------------------------------------------------- run
    def check_call(self, plan_name: str, args: Mapping[str, Any] | None = None) -> Any:
        """Check that ``plan_name`` exists and takes exactly these arguments, without
        running anything (stages call it before they write to the store).

        Returns:
            The plan's definition.

        Raises:
            SpecError: unknown plan, unknown or missing arguments.
        """
        plan = self.library.get(plan_name)
        values = dict(args or {})
        unknown = [a for a in values if a not in plan.params]
        if unknown:
            raise SpecError(f"plan {plan.name!r} has no parameter(s) {', '.join(map(repr, unknown))} "
                            f"(its parameters: {', '.join(plan.params) or 'none'})", file=plan.file, line=plan.line)
        missing = [p for p in plan.required if p not in values]
        if missing:
            raise SpecError(f"plan {plan.name!r} needs argument(s) {', '.join(map(repr, missing))}",
                            file=plan.file, line=plan.line)
        return plan

    def run_info(self, plan_name: str, args: Mapping[str, Any] | None = None, seed: int = 0, *,
                 plan_file: str | None = None, command: str | None = None) -> RunInfo:
        """The metadata of a run of ``plan_name``: what :meth:`run` publishes with
        ``on_run_begin`` and returns in its summary. A stage builds it once, stores it and
        passes it to :meth:`run` (``info=``), so the store and the listeners see the same.

        Args:
            plan_name: The plan to run.
            args: Its arguments as the caller gives them (defaults are not added).
            seed: The run's seed.
            plan_file: The plan file to record; default: the file defining the plan.
            command: The roll command that makes the run.

        Raises:
            SpecError: unknown plan.
        """
        plan = self.library.get(plan_name)
        return RunInfo(plan.name, plan.file if plan_file is None else plan_file, self.world.name, seed,
                       MappingProxyType(dict(args or {})), command)

    def run(self, plan_name: str, args: Mapping[str, Any] | None = None, *, seed: int = 0,
            info: RunInfo | None = None) -> RunSummary:
        """Run a plan to its end in a freshly reset world.

        Args:
            plan_name: The plan to run (the root task).
            args: Its arguments (values, not expressions); omitted optional parameters
                take their defaults.
            seed: Seeds the world (``world.reset(seed)``) and the plan's random functions.
            info: The run's metadata (:meth:`run_info`), published with ``on_run_begin``
                and kept in the summary; default: built as :meth:`run_info` does.

        Returns:
            The run's outcome and its whole task tree.

        Raises:
            SpecError: unknown plan, unknown or missing arguments.
            ValueError: ``info`` names another plan or seed than the call.
        """
        plan = self.check_call(plan_name, args)
        values = dict(args or {})
        if info is not None and (info.plan != plan.name or info.seed != seed):
            raise ValueError(f"the run info is for plan {info.plan!r}, seed {info.seed}; the run is of plan "
                             f"{plan.name!r}, seed {seed}")
        world = self.world
        world.reset(seed)
        self._reset_run_state()
        self._ctx = RunContext(world, random.Random(seed), self._fns)
        self._attach(self.listeners)
        if info is None:
            info = RunInfo(plan.name, plan.file, world.name, seed, MappingProxyType(dict(values)))
        self._publish(self._h_run_begin, info)
        root_step = ast.CallPlan(name=plan.name, args=(), file=plan.file, line=plan.line)
        gen = self._run(root_step, None, None, values)
        abort: _Abort | None = None
        error: Exception | None = None
        ticks = 0
        max_time = self.max_sim_time + EPS
        try:
            next(gen)
            while True:
                world.step()
                ticks += 1
                if self._h_tick:
                    self._publish(self._h_tick, Tick(ticks, world.time, world))
                if world.time > max_time:
                    gen.throw(_Abort(str(FailureClass.TIMEOUT),
                                     f"the run exceeded max_sim_time ({self.max_sim_time:g} simulated s)"))
                next(gen)
        except StopIteration:
            pass
        except _Abort as a:
            abort = a
        except Exception as exc:  # the world or a function raised: record the run as an error
            error = exc
            if gen.gi_frame is not None:
                self._cancel = (INTERNAL_ERROR, f"{type(exc).__name__}: {exc}")
                gen.close()
        root = self._tasks[0]
        if abort is not None:
            status, fcls, fmsg = RunStatus.FAILED, abort.cls, abort.msg
        elif error is not None:
            status, fcls, fmsg = RunStatus.ERROR, INTERNAL_ERROR, f"{type(error).__name__}: {error}"
        elif root.status is _SUCCEEDED:
            status, fcls, fmsg = RunStatus.SUCCEEDED, None, None
        else:
            status, fcls, fmsg = RunStatus.FAILED, root.fclass, root.fmsg
        summary = RunSummary(info=info, status=status, sim_time=world.time, ticks=ticks,
                             tasks=tuple(t.record() for t in self._tasks),
                             result=root.result if status is RunStatus.SUCCEEDED else None,
                             failure_class=fcls, failure_message=fmsg, listener_errors=tuple(self._errors))
        n_errors = len(self._errors)
        self._publish(self._h_run_end, summary)
        if len(self._errors) > n_errors:
            summary = replace(summary, listener_errors=tuple(self._errors))
        return summary


__all__ = ["MAX_PLAN_DEPTH", "RECURSION_LIMIT", "TASK_LIMIT", "Interpreter"]
