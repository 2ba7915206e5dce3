"""The run and collect stages: execute plans in the world, with automata attached, and
record runs, task trees and experiences in the store.

Recorders (the experience automata, the robot path, ``--record-all``) record each run;
an experience sink (:class:`~roll_cli.stages.session.StoreSink`) writes it
(:mod:`roll_cli.core.recording`). ``roll collect`` summarizes run by run
(:class:`CollectResult`), so its memory does not grow with ``--runs``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.enums import RunStatus, TaskKind, TaskStatus
from roll_cli.core.records import Experience, RunInfo, RunSummary
from roll_cli.plan.listener import PlanListener
from roll_cli.stages.session import (
    Session,
    SpecRow,
    StoreSink,
    open_for_writing,
    open_session,
)

if TYPE_CHECKING:
    from roll_cli.automata import ExperienceSpec, PlanSites
    from roll_cli.core.recording import ExperienceSink, Recorder
    from roll_cli.expr.compiler import Function
    from roll_cli.plan import PlanLibrary
    from roll_cli.store import ExperienceStore
    from roll_cli.world.base import World

#: Experience specs shipped with the package (the robot's driven path).
BUILTIN = Path(__file__).resolve().parent / "builtin"


@dataclass(frozen=True)
class LearnedCalls:
    """How often a run's plans called a learned function, and which model answered.

    Attributes:
        function: The function's name in the plans, e.g. ``navigation_time``.
        model: The learning problem (model name) behind it.
        version: The model version that answered; ``None``: no model existed yet and the
            programmed fallback answered.
        calls: How many calls.
    """

    function: str
    model: str
    version: int | None
    calls: int

    def to_json(self) -> dict[str, Any]:
        """Plain data."""
        return {"function": self.function, "model": self.model, "version": self.version, "calls": self.calls}


@dataclass(frozen=True)
class RunResult:
    """One executed and stored run."""

    run_id: int
    summary: RunSummary
    experiences: tuple[Experience, ...] = ()
    #: Automaton data that could not be evaluated in this run (recorded as null): one
    #: line per (spec, automaton, datum, event), naming them, with the count if repeated.
    automaton_errors: tuple[str, ...] = ()
    #: Experiences stored with the run: the automata's, and the built-in recorders'
    #: (the ``robot-path`` trace of ``roll run``, ``--record-all``).
    stored_experiences: int = 0
    #: The stored experiences by automaton (``{"robot-path": 1}`` for a traced run).
    stored_by_automaton: Mapping[str, int] = field(default_factory=dict)
    #: The learned functions the run called, by model version (see :class:`LearnedCalls`).
    learned_calls: tuple[LearnedCalls, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` summary of ``roll run``: ``result`` is the plan's return value,
        ``experiences`` counts the activations of the given experience specs' automata,
        ``stored_by_automaton`` everything stored with the run (the ``robot-path`` trace
        included), and ``learned_calls`` which model versions answered the learned
        functions' calls."""
        from roll_cli.core.values import to_plain

        prims = Counter(t.name for t in self.summary.tasks if t.kind is TaskKind.PRIMITIVE)
        return {
            "run_id": self.run_id,
            "plan": self.summary.info.plan,
            "status": str(self.summary.status),
            "result": to_plain(self.summary.result),
            "sim_time": round(self.summary.sim_time, 6),
            "task_count": len(self.summary.tasks),
            "tasks_per_primitive": dict(sorted(prims.items())),
            "failure_class": self.summary.failure_class,
            "failure_message": self.summary.failure_message,
            "experiences": len(self.experiences),
            "stored_by_automaton": dict(sorted(self.stored_by_automaton.items())),
            "learned_calls": [c.to_json() for c in self.learned_calls],
            # the same calls as the store keeps them (runs.models): with how each version was chosen
            "models": [dict(m) for m in self.summary.models],
            "automaton_errors": list(self.automaton_errors),
        }


@dataclass(frozen=True, slots=True)
class RunLine:
    """What ``roll collect`` keeps of a run once it is stored: its line of output, not
    its task tree or its experiences (those are in the store).

    Attributes:
        run_id: The stored run.
        info: The run's metadata (plan, seed, ...).
        status: How it ended.
        listener_errors: The run's listener and automaton errors.
        json: The run's ``--json`` summary (:meth:`RunResult.to_json`).
    """

    run_id: int
    info: RunInfo
    status: RunStatus
    listener_errors: tuple[str, ...]
    json: dict[str, Any]

    @classmethod
    def of(cls, result: RunResult) -> RunLine:
        """The line of a run's result."""
        s = result.summary
        return cls(result.run_id, s.info, s.status, s.listener_errors, result.to_json())


def _zero() -> dict[str, int]:
    return {"activations": 0, "data": 0, "failures": 0}


@dataclass
class CollectResult:
    """The outcome of ``roll collect``, summarized run by run (:meth:`add`): counts per
    automaton, each distinct automaton error once, and one :class:`RunLine` per run.
    It holds no run's experiences or task tree, so its memory does not grow with them
    (a caller that needs them passes ``on_run`` to :func:`collect`)."""

    runs: list[RunLine] = field(default_factory=list)
    spec_hashes: dict[str, str] = field(default_factory=dict)
    #: Plans the specs anchor on that the run's library does not have (nothing recorded).
    unknown_targets: list[str] = field(default_factory=list)
    #: What the specs ask for that these runs cannot give, each ``file:line: message``:
    #: an interval rate above the world's tick rate (:func:`rate_warnings`), an anchor
    #: that no task of the plans matches (:func:`check_experience_specs`).
    warnings: list[str] = field(default_factory=list)
    #: Every automaton of the specs (hierarchical names), recorded or not.
    automata: tuple[str, ...] = ()
    _counts: dict[str, dict[str, int]] = field(default_factory=dict, repr=False)
    _errors: dict[str, None] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for a in self.automata:
            self._counts.setdefault(a, _zero())

    def add(self, result: RunResult) -> None:
        """Summarize one more run: count its experiences, keep its line, drop the rest."""
        counts = self._counts
        for e in result.experiences:
            c = counts.get(e.automaton)
            if c is None:
                c = counts[e.automaton] = _zero()
            c["activations"] += 1
            c["data"] += len(e.data)
            c["failures"] += 1 if e.outcome == TaskStatus.FAILED else 0
        self._errors.update(dict.fromkeys(result.automaton_errors))
        self.runs.append(RunLine.of(result))

    def merge(self, other: CollectResult) -> None:
        """Fold in another worker's result (a campaign's chunk): its runs, counts,
        warnings and errors; runs stay in seed order."""
        self.runs.extend(other.runs)
        self.runs.sort(key=lambda r: r.info.seed)
        for a, c in other._counts.items():
            mine = self._counts.setdefault(a, _zero())
            for k, v in c.items():
                mine[k] += v
        self._errors.update(other._errors)
        self.spec_hashes.update(other.spec_hashes)
        self.unknown_targets = sorted({*self.unknown_targets, *other.unknown_targets})
        self.warnings.extend(w for w in other.warnings if w not in self.warnings)

    @property
    def succeeded(self) -> int:
        """How many runs succeeded."""
        return sum(1 for r in self.runs if r.status == RunStatus.SUCCEEDED)

    def counts(self) -> dict[str, dict[str, int]]:
        """Per automaton (every one of the specs, zero if it recorded nothing):
        activations, data values and failed activations."""
        return {k: dict(v) for k, v in sorted(self._counts.items())}

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` summary of ``roll collect``."""
        return {
            "runs": [r.json for r in self.runs],
            "experiences": {k: v["activations"] for k, v in self.counts().items()},
            "unknown_targets": self.unknown_targets,
            "warnings": self.warnings,
            "automaton_errors": self.automaton_errors(),
        }

    def automaton_errors(self) -> list[str]:
        """The runs' automaton errors, each distinct line once (in first-seen order)."""
        return list(self._errors)

    def listener_errors(self) -> list[str]:
        """The runs' listener and automaton errors, each distinct line once (in
        first-seen order)."""
        return list(dict.fromkeys(e for r in self.runs for e in r.listener_errors))


def execute(session: Session, sink: ExperienceSink, plan_name: str | None, args: dict[str, Any],
            seeds: Sequence[int], *, listeners: Sequence[PlanListener] = (), automata: Recorder | None = None,
            specs: Sequence[SpecRow] = (), on_run: Callable[[RunResult], None] | None = None,
            store_experiences: bool = True, recorders: Sequence[Recorder] = (),
            on_start: Callable[[], None] | None = None, command: str | None = None) -> list[RunResult]:
    """:func:`execute_each`, every result kept: the runs' results, in seed order (for a
    few runs whose experiences the caller needs, e.g. ``roll run`` and ``roll evaluate``)."""
    return list(execute_each(session, sink, plan_name, args, seeds, listeners=listeners, automata=automata,
                             specs=specs, on_run=on_run, store_experiences=store_experiences,
                             recorders=recorders, on_start=on_start, command=command))


def execute_each(session: Session, sink: ExperienceSink, plan_name: str | None, args: dict[str, Any],
                 seeds: Sequence[int], *, listeners: Sequence[PlanListener] = (), automata: Recorder | None = None,
                 specs: Sequence[SpecRow] = (), on_run: Callable[[RunResult], None] | None = None,
                 store_experiences: bool = True, recorders: Sequence[Recorder] = (),
                 on_start: Callable[[], None] | None = None, command: str | None = None) -> Iterator[RunResult]:
    """Run a plan once per seed, handing each run (and its experiences) to ``sink``;
    yields each run's result as soon as it is written (a caller that summarizes keeps
    no run it is done with).

    ``command`` is the roll command that makes the runs (``run``, ``collect``,
    ``evaluate``, ``experiment``), stored with each run for ``roll store runs``.

    ``automata`` is the recorder whose experiences the run's result reports;
    ``recorders`` are more (the built-in robot path, ``--record-all``) whose experiences
    are stored too. Both are plan listeners that are recorders
    (:class:`~roll_cli.core.recording.Recorder`): they record, the sink writes.
    ``specs`` are the (kind, name, content hash, text) of the specs behind them,
    registered with the sink.

    Everything is checked first — the plan and its arguments, the fluents and functions
    the plans and automata name (building the interpreter checks them) — and only then
    is anything written, so bad input never leaves a row behind.

    With ``store_experiences=False`` (evaluation runs, held-out data) the experiences are
    returned but only the run and its task tree are stored.

    Each run's :class:`~roll_cli.core.records.RunInfo` is built once: the sink stores it
    and the listeners see it.
    """
    from roll_cli.learning.functions import learned_calls, learned_choices, models_used
    from roll_cli.plan import Interpreter

    plan = plan_name or session.library.default_plan
    all_listeners: list[Any] = [*listeners, *recorders]  # recorders are plan listeners too
    if automata is not None:
        all_listeners.append(automata)
    interp = Interpreter(session.library, session.world, listeners=all_listeners, functions=session.functions)
    interp.check_call(plan, args)  # unknown plan or arguments: SpecError, before any write
    spec_ids = sink.register_specs(specs)
    if on_start is not None:  # everything is checked: the first run starts now
        on_start()
    recording = [r for r in (automata, *recorders) if r is not None]
    for seed in seeds:
        for r in recording:
            r.reset()
        info = interp.run_info(plan, args, seed, plan_file=session.plan_file, command=command)
        run_id = sink.begin(info, datetime.now(UTC))
        calls_before = learned_calls(session.functions)
        choices_before = learned_choices(session.functions)
        summary = interp.run(plan, args, seed=seed, info=info)
        calls = _calls_since(calls_before, learned_calls(session.functions))
        used = models_used(choices_before, session.functions)
        if used:  # stored with the run (runs.models): which versions answered, and why them
            summary = replace(summary, models=tuple(used))
        experiences = tuple(automata.experiences()) if automata is not None else ()
        stored = merge_keys([experiences if store_experiences else (), *(r.experiences() for r in recorders)])
        errors = tuple(line for r in recording for line in r.error_lines())
        if errors:  # kept with the run, beside the errors of detached listeners
            summary = replace(summary, listener_errors=(*summary.listener_errors, *errors))
        sink.finish(run_id, summary, stored, spec_ids, datetime.now(UTC))
        result = RunResult(run_id=run_id, summary=summary, experiences=experiences, automaton_errors=errors,
                           stored_experiences=len(stored), stored_by_automaton=Counter(e.automaton for e in stored),
                           learned_calls=calls)
        if on_run is not None:
            on_run(result)
        yield result


def _calls_since(before: Mapping[tuple[str, str, int | None], int],
                 after: Mapping[tuple[str, str, int | None], int]) -> tuple[LearnedCalls, ...]:
    """The learned-function calls of one run: the counts after it minus those before."""
    out = [LearnedCalls(fn, model, version, n - before.get((fn, model, version), 0))
           for (fn, model, version), n in after.items()]
    return tuple(sorted((c for c in out if c.calls), key=lambda c: (c.function, c.version is None, c.version or 0)))


def merge_keys(groups: Sequence[Sequence[Experience]]) -> list[Experience]:
    """Experiences of several listeners of one run, with their keys (unique only within
    each listener) shifted so that they are unique in the run; parent links move along."""
    out: list[Experience] = []
    offset = 0
    for group in groups:
        if offset:
            out.extend(replace(e, key=e.key + offset,
                               parent_key=None if e.parent_key is None else e.parent_key + offset) for e in group)
        else:
            out.extend(group)
        offset = max((e.key for e in out), default=0)
    return out


def spec_rows(specs: Sequence[ExperienceSpec]) -> list[SpecRow]:
    """(kind, name, content hash, text) of experience specs, for :func:`execute`."""
    return [("experience", s.name, s.content_hash, s.text) for s in specs]


def load_specs(spec_files: Sequence[str | Path], session: Session,
               unknown_targets: list[str] | None = None,
               warnings: list[str] | None = None) -> list[ExperienceSpec]:
    """Load experience specs, checking names against the plans and the world.

    An automaton anchored on a plan this library does not have is accepted (it records
    nothing in these runs) and its target is appended to ``unknown_targets``, so the
    stage can warn: specs describe experience independently of the plan that runs now.
    ``warnings`` receives what :func:`check_experience_specs` warns of.
    """
    return check_experience_specs(spec_files, world=session.world, functions=session.functions,
                                  library=session.library, unknown_targets=unknown_targets, warnings=warnings)


def check_experience_specs(spec_files: Sequence[str | Path], *, world: World, functions: Mapping[str, Function],
                           library: PlanLibrary | None = None,
                           unknown_targets: list[str] | None = None,
                           warnings: list[str] | None = None,
                           sites: PlanSites | None = None) -> list[ExperienceSpec]:
    """The one static check of experience specs: `roll collect` and `roll evaluate` run it
    before their first run, and `roll spec validate` runs it too (against ``--plan`` and
    ``--world`` when given), so that validate accepts exactly what collect accepts.

    Args:
        spec_files: The experience specs.
        world: The world (its primitives and fluent names).
        functions: The functions expressions may call (the world's and learned ones).
        library: The plan library; ``None``: locals of plan-anchored automata are not
            checked (primitive-anchored ones are: their locals are the parameters).
        unknown_targets: Receives plan-execution targets that name no plan or primitive.
        warnings: Receives, each as ``file:line: message``, what is valid but cannot be
            given: a task-path anchor no task of the plans matches and a position no
            plan call reaches (against ``library``, else against ``sites``), and an
            interval rate above the world's tick rate (:func:`rate_warnings`).
        sites: The tasks of the plans to warn against when ``library`` is ``None``
            (``roll spec validate`` without ``--plan``: the shipped plans).

    Raises:
        SpecError: the first problem, with the file and line.
    """
    from roll_cli.automata import load_experience_spec, plan_sites

    if warnings is None:
        sites = None
    elif library is not None:
        sites = plan_sites(library.plans, f"the plans of {Path(library.files[0]).name}")
    specs = [
        load_experience_spec(f, plans=library, primitives=world.primitives(), fluent_names=world.fluent_names(),
                             functions=functions, strict_targets=False, unknown_targets=unknown_targets,
                             sites=sites, warnings=warnings)
        for f in spec_files
    ]
    if warnings is not None:
        warnings.extend(rate_warnings(specs, world.dt))
    return specs


def rate_warnings(specs: Sequence[ExperienceSpec], dt: float) -> list[str]:
    """One ``file:line: message`` per automaton whose interval rate the world's tick
    caps: interval data is sampled at ticks, so at most ``1/dt`` times a second (see
    docs/automata.md, "Interval data")."""
    from roll_cli.core.errors import SpecError

    cap = 1.0 / dt
    return [str(SpecError(f"automaton {a.path!r}: interval rate {a.rate:g} Hz is capped at {cap:g} Hz by the "
                          f"world's {dt:g} s tick", file=s.file, line=a.rate_line or a.line))
            for s in specs for a in s.walk() if a.interval and a.rate > cap * (1 + 1e-9)]


def effective_rates(specs: Sequence[ExperienceSpec], dt: float) -> dict[str, float]:
    """The interval rate each automaton of ``specs`` is sampled at in a world that
    ticks every ``dt`` s, ``{"SPEC/AUTOMATON": Hz}``: the rate asked for, at most one
    sample per tick (``1/dt``). Automata without interval data are left out."""
    cap = 1.0 / dt
    return {f"{s.name}/{a.path}": min(a.rate, cap) for s in specs for a in s.walk() if a.interval}


def collect(spec_files: Sequence[str | Path], plan_file: str | Path, store_url: str, *, plan_name: str | None = None,
            runs: int = 1, seed: int = 0, world_file: str | None = None, args: dict[str, Any] | None = None,
            listeners: Sequence[PlanListener] = (), on_run: Callable[[RunResult], None] | None = None,
            learned_specs: Sequence[str | Path] = (), lock_timeout: float | None = None,
            on_start: Callable[[], None] | None = None, command: str = "collect",
            trace: bool = True, seeds: Sequence[int] | None = None,
            make_sink: Callable[[ExperienceStore, float, dict[str, float]], ExperienceSink] | None = None,
            ) -> CollectResult:
    """``roll collect``: run a plan ``runs`` times with all automata of the specs attached.

    With ``trace`` the built-in ``robot-path`` automaton records each run's driven path
    too, as ``roll run`` does (for ``roll world show --run``); it is stored with the run
    and is not among the collected experiences counted in the result.

    The result is summarized run by run (:class:`CollectResult`): memory does not grow
    with ``runs``. ``on_run`` gets each run's whole result (its experiences included)
    once it is stored.

    Everything that can be wrong with the input (specs, plan, world, store) is checked
    before the first run, so bad input never half-writes to the store.

    ``seeds`` replaces ``seed + i for i in range(runs)`` (a campaign's chunk of runs;
    ``[]`` checks everything and runs nothing); ``make_sink(store, tick, rates)``
    replaces the :class:`StoreSink` (a campaign's, :mod:`roll_cli.stages.campaign`).
    """
    from roll_cli.automata import AutomataListener
    from roll_cli.stages.learn import learned_functions_for

    with open_for_writing(store_url, lock_timeout=lock_timeout) as store:
        learned = learned_functions_for(store, learned_specs, plan_file)
        session = open_session(plan_file, world_file=world_file, learned=learned)
        try:
            unknown: list[str] = []
            warned: list[str] = []
            specs = load_specs(spec_files, session, unknown, warned) if spec_files else []
            if plan_name:
                session.library.get(plan_name)
            automata = AutomataListener(specs, functions=session.functions, fluents=session.world) if specs else None
            recorders, trace_rows, trace_specs = _path_trace(session) if trace else ([], [], [])
            out = CollectResult(spec_hashes={s.name: s.content_hash for s in specs},
                                unknown_targets=sorted(set(unknown)), warnings=warned,
                                automata=tuple(n.path for n in automata.nodes) if automata is not None else ())
            dt = session.world.dt
            rates = effective_rates([*specs, *trace_specs], dt)
            sink = StoreSink(store, tick=dt, rates=rates) if make_sink is None else make_sink(store, dt, rates)
            todo = [seed + i for i in range(runs)] if seeds is None else list(seeds)
            for result in execute_each(session, sink, plan_name, dict(args or {}), todo, listeners=listeners, automata=automata,
                                       specs=[*spec_rows(specs), *trace_rows], on_run=on_run, on_start=on_start,
                                       command=command, recorders=recorders):
                out.add(result)
            return out
        finally:
            session.close()


def run(plan_file: str | Path, store_url: str, *, plan_name: str | None = None, seed: int = 0,
        world_file: str | None = None, args: dict[str, Any] | None = None, gui: bool = False,
        listeners: Sequence[PlanListener] = (), learned_specs: Sequence[str | Path] = (),
        record_all: bool = False, trace: bool = True, lock_timeout: float | None = None) -> RunResult:
    """``roll run``: run a plan once and record the run and its task tree.

    With ``trace`` the built-in ``robot-path`` automaton records the driven path (for
    ``roll world show --run``). With ``record_all`` every fluent is also logged at every
    tick (see :mod:`roll_cli.stages.record_all`).
    """
    from roll_cli.stages.learn import learned_functions_for

    with open_for_writing(store_url, lock_timeout=lock_timeout) as store:
        learned = learned_functions_for(store, learned_specs, plan_file)
        session = open_session(plan_file, world_file=world_file, gui=gui, learned=learned)
        try:
            recorders, specs, trace_specs = _path_trace(session) if trace else ([], [], [])
            if record_all:
                from roll_cli.stages import record_all as ra

                recorders.append(ra.RecordAllListener())
                specs.append(ra.SPEC_ROW)
            dt = session.world.dt
            sink = StoreSink(store, tick=dt, rates=effective_rates(trace_specs, dt))  # record-all samples every tick
            return execute(session, sink, plan_name, dict(args or {}), [seed], listeners=listeners,
                           specs=specs, recorders=recorders, command="run")[0]
        finally:
            session.close()


def _path_trace(session: Session) -> tuple[list[Recorder], list[SpecRow], list[ExperienceSpec]]:
    """The recorder of the built-in ``robot-path`` automaton (the driven path, for ``roll
    world show --run``), its spec row and its loaded spec, for :func:`execute`."""
    if "robot" not in session.world.fluent_names():  # a world without a robot pose has no path to draw
        return [], [], []
    from roll_cli.automata import AutomataListener

    path_spec = load_specs([BUILTIN / "robot_path.yaml"], session)
    return ([AutomataListener(path_spec, functions=session.functions, fluents=session.world)], spec_rows(path_spec),
            path_spec)
