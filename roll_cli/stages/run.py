"""The run and collect stages: execute plans in the world, with automata attached, and
record runs, task trees and experiences in the store."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from roll_cli.core.enums import TaskKind, TaskStatus
from roll_cli.core.errors import RollError
from roll_cli.core.records import Experience, RunSummary
from roll_cli.plan.listener import PlanListener
from roll_cli.stages.session import Session, open_session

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
            "automaton_errors": list(self.automaton_errors),
        }


@dataclass
class CollectResult:
    """The outcome of ``roll collect``: the runs and the experiences per automaton."""

    runs: list[RunResult] = field(default_factory=list)
    spec_hashes: dict[str, str] = field(default_factory=dict)
    #: Plans the specs anchor on that the run's library does not have (nothing recorded).
    unknown_targets: list[str] = field(default_factory=list)
    #: Every automaton of the specs (hierarchical names), recorded or not.
    automata: tuple[str, ...] = ()

    def counts(self) -> dict[str, dict[str, int]]:
        """Per automaton (every one of the specs, zero if it recorded nothing):
        activations, data values and failed activations."""
        out: dict[str, dict[str, int]] = {a: {"activations": 0, "data": 0, "failures": 0} for a in self.automata}
        for r in self.runs:
            for e in r.experiences:
                c = out.setdefault(e.automaton, {"activations": 0, "data": 0, "failures": 0})
                c["activations"] += 1
                c["data"] += len(e.data)
                c["failures"] += 1 if e.outcome == TaskStatus.FAILED else 0
        return dict(sorted(out.items()))

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` summary of ``roll collect``."""
        return {
            "runs": [r.to_json() for r in self.runs],
            "experiences": {k: v["activations"] for k, v in self.counts().items()},
            "unknown_targets": self.unknown_targets,
            "automaton_errors": self.automaton_errors(),
        }

    def automaton_errors(self) -> list[str]:
        """The runs' automaton errors, each distinct line once (in first-seen order)."""
        return list(dict.fromkeys(e for r in self.runs for e in r.automaton_errors))


def execute(session: Session, store: Any, plan_name: str | None, args: dict[str, Any], seeds: Sequence[int], *,
            listeners: Sequence[PlanListener] = (), automata: Any = None,
            specs: Sequence[tuple[str, str, str, str]] = (),
            on_run: Callable[[RunResult], None] | None = None, store_experiences: bool = True,
            recorders: Sequence[Any] = (), on_start: Callable[[], None] | None = None,
            command: str | None = None) -> list[RunResult]:
    """Run a plan once per seed, recording each run (and its experiences) in the store.

    ``command`` is the roll command that makes the runs (``run``, ``collect``,
    ``evaluate``, ``experiment``), stored with each run for ``roll store runs``.

    ``automata`` is the listener whose experiences the run's result reports;
    ``recorders`` are more listeners with ``reset()``/``experiences()`` (the built-in
    robot path, ``--record-all``) whose experiences are stored too. ``specs`` are the
    (kind, name, content hash, text) of the specs behind them, registered in the store.

    Everything is checked first — the plan and its arguments, the fluents and functions
    the plans and automata name (building the interpreter checks them) — and only then
    is anything written, so bad input never leaves a row behind.

    With ``store_experiences=False`` (evaluation runs, held-out data) the experiences are
    returned but only the run and its task tree are stored.

    Each run is committed on its own: ``begin_run`` commits a RUNNING row first, and
    ``finish_run`` writes the task tree, the experiences and the final status in one
    transaction, so a kill leaves earlier runs intact and the cut run incomplete.
    """
    from roll_cli.learning.functions import learned_calls
    from roll_cli.plan import Interpreter

    plan = plan_name or session.library.default_plan
    all_listeners = [*listeners, *recorders]
    if automata is not None:
        all_listeners.append(automata)
    interp = Interpreter(session.library, session.world, listeners=all_listeners, functions=session.functions)
    interp.check_call(plan, args)  # unknown plan or arguments: SpecError, before any write
    spec_ids = {h: store.register_spec(kind, name, h, text) for kind, name, h, text in specs}
    if on_start is not None:  # everything is checked: the first run starts now
        on_start()
    results: list[RunResult] = []
    for seed in seeds:
        for r in (automata, *recorders):
            if r is not None:
                r.reset()
        from roll_cli.core.records import RunInfo

        info = RunInfo(plan=plan, plan_file=session.plan_file, world=session.world.name, seed=seed, args=args,
                       command=command)
        run_id = store.begin_run(info, datetime.now(UTC))
        calls_before = learned_calls(session.functions)
        summary = interp.run(plan, args, seed=seed)
        calls = _calls_since(calls_before, learned_calls(session.functions))
        experiences = tuple(automata.experiences()) if automata is not None else ()
        stored = merge_keys([experiences if store_experiences else (), *(r.experiences() for r in recorders)])
        errors = automaton_errors([automata, *recorders])
        if errors:  # kept with the run, beside the errors of detached listeners
            summary = replace(summary, listener_errors=(*summary.listener_errors, *errors))
        store.finish_run(run_id, summary, stored, spec_ids, datetime.now(UTC))
        result = RunResult(run_id=run_id, summary=summary, experiences=experiences, automaton_errors=errors,
                           stored_experiences=len(stored), stored_by_automaton=Counter(e.automaton for e in stored),
                           learned_calls=calls)
        results.append(result)
        if on_run is not None:
            on_run(result)
    return results


def _calls_since(before: Mapping[tuple[str, str, int | None], int],
                 after: Mapping[tuple[str, str, int | None], int]) -> tuple[LearnedCalls, ...]:
    """The learned-function calls of one run: the counts after it minus those before."""
    out = [LearnedCalls(fn, model, version, n - before.get((fn, model, version), 0))
           for (fn, model, version), n in after.items()]
    return tuple(sorted((c for c in out if c.calls), key=lambda c: (c.function, c.version is None, c.version or 0)))


def automaton_errors(listeners: Sequence[Any]) -> tuple[str, ...]:
    """One line per automaton datum that failed at run time in the listeners' last run:
    the spec, the automaton, the datum and event, the first message, and how often."""
    out: list[str] = []
    for lst in listeners:
        counts = getattr(lst, "error_counts", None)
        for err in getattr(lst, "errors", ()) if counts is not None else ():
            n = counts.get((err.spec, err.automaton, err.datum, err.event), 1)
            out.append(f"automaton error: {err}" + (f" ({n} times in this run)" if n > 1 else ""))
    return tuple(out)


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


def spec_rows(specs: Sequence[Any]) -> list[tuple[str, str, str, str]]:
    """(kind, name, content hash, text) of experience specs, for :func:`execute`."""
    return [("experience", s.name, s.content_hash, s.text) for s in specs]


def load_specs(spec_files: Sequence[str | Path], session: Session,
               unknown_targets: list[str] | None = None) -> list[Any]:
    """Load experience specs, checking names against the plans and the world.

    An automaton anchored on a plan this library does not have is accepted (it records
    nothing in these runs) and its target is appended to ``unknown_targets``, so the
    stage can warn: specs describe experience independently of the plan that runs now.
    """
    return check_experience_specs(spec_files, world=session.world, functions=session.functions,
                                  library=session.library, unknown_targets=unknown_targets)


def check_experience_specs(spec_files: Sequence[str | Path], *, world: Any, functions: Mapping[str, Any],
                           library: Any = None, unknown_targets: list[str] | None = None) -> list[Any]:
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

    Raises:
        SpecError: the first problem, with the file and line.
    """
    from roll_cli.automata import load_experience_spec

    return [
        load_experience_spec(f, plans=library, primitives=world.primitives(), fluent_names=world.fluent_names(),
                             functions=functions, strict_targets=False, unknown_targets=unknown_targets)
        for f in spec_files
    ]


def collect(spec_files: Sequence[str | Path], plan_file: str | Path, store_url: str, *, plan_name: str | None = None,
            runs: int = 1, seed: int = 0, world_file: str | None = None, args: dict[str, Any] | None = None,
            listeners: Sequence[PlanListener] = (), on_run: Callable[[RunResult], None] | None = None,
            learned_specs: Sequence[str | Path] = (), lock_timeout: float | None = None,
            on_start: Callable[[], None] | None = None, command: str = "collect",
            trace: bool = True) -> CollectResult:
    """``roll collect``: run a plan ``runs`` times with all automata of the specs attached.

    With ``trace`` the built-in ``robot-path`` automaton records each run's driven path
    too, as ``roll run`` does (for ``roll world show --run``); it is stored with the run
    and is not among the collected experiences counted in the result.

    Everything that can be wrong with the input (specs, plan, world, store) is checked
    before the first run, so bad input never half-writes to the store.
    """
    from roll_cli.automata import AutomataListener

    with open_for_writing(store_url, lock_timeout=lock_timeout) as store:
        learned = learned_functions_for(store, learned_specs, plan_file)
        session = open_session(plan_file, world_file=world_file, learned=learned)
        try:
            unknown: list[str] = []
            specs = load_specs(spec_files, session, unknown) if spec_files else []
            if plan_name:
                session.library.get(plan_name)
            automata = AutomataListener(specs, functions=session.functions, fluents=session.world) if specs else None
            recorders, trace_rows = _path_trace(session) if trace else ([], [])
            results = execute(session, store, plan_name, dict(args or {}), [seed + i for i in range(runs)],
                              listeners=listeners, automata=automata, specs=[*spec_rows(specs), *trace_rows],
                              on_run=on_run, on_start=on_start, command=command, recorders=recorders)
            return CollectResult(runs=results, spec_hashes={s.name: s.content_hash for s in specs},
                                 unknown_targets=sorted(set(unknown)),
                                 automata=tuple(n.path for n in automata.nodes) if automata is not None else ())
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
    with open_for_writing(store_url, lock_timeout=lock_timeout) as store:
        learned = learned_functions_for(store, learned_specs, plan_file)
        session = open_session(plan_file, world_file=world_file, gui=gui, learned=learned)
        try:
            recorders, specs = _path_trace(session) if trace else ([], [])
            if record_all:
                from roll_cli.stages import record_all as ra

                recorders.append(ra.RecordAllListener())
                specs.append(ra.SPEC_ROW)
            return execute(session, store, plan_name, dict(args or {}), [seed], listeners=listeners,
                           specs=specs, recorders=recorders, command="run")[0]
        finally:
            session.close()


def _path_trace(session: Session) -> tuple[list[Any], list[tuple[str, str, str, str]]]:
    """The recorder of the built-in ``robot-path`` automaton (the driven path, for ``roll
    world show --run``) and its spec row, for :func:`execute`."""
    from roll_cli.automata import AutomataListener

    path_spec = load_specs([BUILTIN / "robot_path.yaml"], session)
    return [AutomataListener(path_spec, functions=session.functions, fluents=session.world)], spec_rows(path_spec)


def _sqlite_file(store_url: str) -> Path | None:
    """The file of a SQLite store given as a path or a ``sqlite:///`` URL."""
    if "://" not in store_url:
        return Path(store_url)
    if store_url.startswith("sqlite:///") and ":memory:" not in store_url:
        return Path(store_url[len("sqlite:///"):].split("?")[0])
    return None


def _missing_dirs(directory: Path) -> list[Path]:
    """``directory`` and those of its ancestors that do not exist, deepest first."""
    out: list[Path] = []
    for d in (directory, *directory.parents):
        if d.exists():
            break
        out.append(d)
    return out


@contextmanager
def open_for_writing(store_url: str, *, lock_timeout: float | None = None) -> Iterator[Any]:
    """Open (creating if needed) the store a stage writes to.

    If the command fails (a user error, or a crash such as a world that cannot load)
    and the SQLite store file was created by this call and holds no data (no run,
    experience, abstract row, model or evaluation; spec registrations do not count), it
    is removed again — unless another process has
    it open (:func:`roll_cli.store.engine.remove_if_unused`): bad input leaves nothing
    behind, and a concurrent writer never loses its runs. The directories its creation
    made (``data/`` of the default store) go with it, when empty. An interrupt (Ctrl-C)
    keeps it.
    """
    from roll_cli.store import open_store

    path = _sqlite_file(store_url)
    existed = path is None or path.exists()
    # directories the store's creation makes (the default store's data/): removed with it
    made_dirs = [] if path is None else _missing_dirs(path.parent)
    store = open_store(store_url, create=True, lock_timeout=lock_timeout)
    try:
        yield store
    except Exception:
        empty = False
        if not existed:
            try:
                st = store.stats()
                # spec registrations alone are not data (a failed learn registers its own)
                empty = not (st.runs or st.experiences or st.abstract_rows or st.models or st.evaluations)
            except RollError:
                empty = False  # cannot tell: keep the file
        store.close()
        if empty and path is not None:
            from roll_cli.store.engine import remove_if_unused

            if remove_if_unused(path):
                for d in made_dirs:  # deepest first; a directory something else wrote into stays
                    try:
                        d.rmdir()
                    except OSError:
                        break
        raise
    finally:
        store.close()


def learned_functions_for(store: Any, learned_specs: Sequence[str | Path],
                          plan_file: str | Path | None = None) -> dict[str, Any]:
    """The learned functions of the given learning specs and of those ``plan_file``
    declares under ``learned:`` (:func:`roll_cli.stages.session.learning_specs_for`),
    reading models from ``store``."""
    from roll_cli.stages.session import learning_specs_for

    specs = learning_specs_for(plan_file, learned_specs)
    if not specs:
        return {}
    from roll_cli.stages.learn import learned_functions_on_store

    return learned_functions_on_store(store, specs)
