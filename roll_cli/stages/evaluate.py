"""``roll evaluate``: run a plan and compare the predictions of learned models and
programmed functions with what happened.

Evaluation runs are held-out test data (docs/decisions.md, D5): the run and its task
tree are stored, the comparison goes to the evaluations table, and the activations are
not stored as raw experience, so they never leak into training.

Each prediction is made from the raw values at the task's begin, through the learning
problem's input conversion: exactly what a plan calling the learned function would get.

A model is never scored on a run it trained on (docs/decisions.md): the simulation is
deterministic, so an evaluation run with the plan, world, seed and arguments of one of
the scored model version's training runs replays it. Before any run starts, the runs of
the model's training experiences (``trained_on``) are compared with the evaluation
runs; a repeat is refused (:class:`TrainingRunsError`, exit 2) unless
``allow_training_runs`` is given, and the evaluation is then stored with that flag.
Evaluation seeds default to :data:`DEFAULT_EVALUATION_SEED` and up, a range that
``roll run`` and ``roll collect`` (seed 0 and up) never reach by default.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from roll_cli.core.errors import LearningError, SpecError
from roll_cli.core.records import Experience, RunInfo, RunSummary
from roll_cli.evaluation import PredictorScore, score
from roll_cli.stages.learn import learned_functions_for
from roll_cli.stages.run import RunResult, effective_rates, execute, load_specs
from roll_cli.stages.session import StoreSink, open_session
from roll_cli.store.rows import RunRow

if TYPE_CHECKING:
    from roll_cli.abstraction import Abstraction
    from roll_cli.learning import LearningProblem
    from roll_cli.store import ExperienceStore

#: The first evaluation seed by default: far above the seeds ``roll run`` and ``roll
#: collect`` use by default (0, 1, 2, ...), so default evaluation runs are never
#: default training runs.
DEFAULT_EVALUATION_SEED = 1_000_000

#: Colliding runs named in a refusal before the rest are counted.
_NAMED = 5


class TrainingRunsError(LearningError):
    """An evaluation run would repeat a run the scored model trained on, or the store
    cannot tell which runs it trained on."""


@dataclass(frozen=True)
class TrainingRepeat:
    """An evaluation run that repeats a training run of a scored model version."""

    model: str
    version: int
    seed: int
    run: RunRow

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json`` and the stored evaluation."""
        return {"model": self.model, "version": self.version, "seed": self.seed, "training_run": self.run.id,
                "plan": self.run.plan, "world": self.run.world, "args": self.run.args}


@dataclass(frozen=True)
class HeldOutCheck:
    """What the training-run check found for the scored model versions.

    Attributes:
        repeats: Evaluation runs that repeat a training run.
        unknown: Per model version (``name vN``), why its training runs cannot all be
            known (no training ids stored, or training experiences pruned).
    """

    repeats: tuple[TrainingRepeat, ...] = ()
    unknown: tuple[str, ...] = ()

    @property
    def clean(self) -> bool:
        """Every evaluation run is known not to be a training run."""
        return not self.repeats and not self.unknown

    def message(self) -> str:
        """One line naming the colliding runs (the first few per model) and what to do."""
        parts: list[str] = []
        by_model: dict[tuple[str, int], list[TrainingRepeat]] = {}
        for r in self.repeats:
            by_model.setdefault((r.model, r.version), []).append(r)
        for (m, v), reps in by_model.items():
            named = ", ".join(f"run {r.run.id} (plan {r.run.plan!r}, seed {r.seed})" for r in reps[:_NAMED])
            more = f" and {len(reps) - _NAMED} more" if len(reps) > _NAMED else ""
            parts.append(f"model {m!r} v{v} trained on {named}{more}")
        text = ("evaluation runs would repeat training runs (same plan, world, seed and arguments, and the "
                "simulation is deterministic): " + "; ".join(parts)) if parts else ""
        if self.unknown:
            text += ("; also: " if text else "cannot check that the evaluation runs are held out: ")
            text += "; ".join(self.unknown)
        fix = (f"Choose other seeds with --seed (evaluate's default, {DEFAULT_EVALUATION_SEED}, is outside "
               "collection's default range), or pass --allow-training-runs to score on them anyway"
               if self.repeats else "Pass --allow-training-runs to evaluate anyway")
        return f"{text}. {fix} (the evaluation is then stored with that flag)"


def check_held_out(store: ExperienceStore, models: Sequence[tuple[str, int]], *, plan: str, world: str,
                   seeds: Sequence[int], args: dict[str, Any]) -> HeldOutCheck:
    """Compare the evaluation runs (``plan``, ``world``, each of ``seeds``, ``args``)
    with the training runs of each model version (name, version).

    The training runs are those of the experiences the version's rows came from
    (``trained_on``, stored by ``roll learn``). Linear in the training ids and runs.
    """
    wanted = {int(s) for s in seeds}
    repeats: list[TrainingRepeat] = []
    unknown: list[str] = []
    for name, version in dict.fromkeys(models):  # a model given twice is checked once
        row = store.model(name, version)
        ids = row.trained_on
        if not ids:
            unknown.append(f"model {name!r} v{version} stores no training experience ids")
            continue
        train_runs, missing = store.runs_of_experiences(ids)
        if missing:
            unknown.append(f"{missing} of the {len(set(ids))} experiences model {name!r} v{version} trained on "
                           "are no longer in the store (pruned?)")
        repeats.extend(TrainingRepeat(name, version, r.seed, r) for r in train_runs
                       if r.plan == plan and r.world == world and r.seed in wanted and (r.args or {}) == args)
    repeats.sort(key=lambda r: (r.model, r.version, r.seed, r.run.id))
    return HeldOutCheck(tuple(repeats), tuple(unknown))


@dataclass(frozen=True)
class Prediction:
    """One task of an evaluation run: what happened and what each predictor said."""

    run_id: int
    experience_key: int
    actual: float
    predicted: dict[str, float]


@dataclass
class EvaluateResult:
    """The outcome of ``roll evaluate``."""

    plan: str
    runs: list[RunResult]
    predictors: list[PredictorScore]
    predictions: list[Prediction] = field(default_factory=list)
    evaluation_ids: list[int] = field(default_factory=list)
    #: The training-run check; not clean only with ``allow_training_runs``.
    held_out: HeldOutCheck = field(default_factory=HeldOutCheck)
    allow_training_runs: bool = False

    def score(self, name: str) -> PredictorScore:
        """The score of one predictor."""
        for p in self.predictors:
            if p.name == name:
                return p
        raise KeyError(name)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {
            "plan": self.plan,
            "runs": [r.run_id for r in self.runs],
            "seeds": [r.summary.info.seed for r in self.runs],
            "tasks": len(self.predictions),
            "predictors": [p.to_json() for p in self.predictors],
            "evaluation_ids": self.evaluation_ids,
            "held_out": self.held_out.clean,
            "allow_training_runs": self.allow_training_runs,
            "repeated_training_runs": [r.to_json() for r in self.held_out.repeats],
            "unchecked": list(self.held_out.unknown),
        }


def _resolve_model(ref: str) -> Path:
    """``--model``: a name (no ``/``, no suffix) is a learning spec shipped with roll
    (``learn/NAME.yaml``); anything else is the user's spec file, as typed."""
    from roll_cli.data import find, is_name, names

    if is_name(ref):
        found = find("specs", ref, under="learn")
        if found is None:
            raise SpecError(f"--model {ref!r}: no learning spec of that name ships with roll (shipped: "
                            f"{', '.join(names('specs', 'learn'))}); give your spec's file, e.g. "
                            f"--model specs/learn/{ref}.yaml")
        return found
    p = Path(ref)
    if not (p.exists() or p.is_symlink()):
        raise SpecError("no such learning spec", file=ref)
    return p


def _check_shipped_is_newest(store: ExperienceStore, ref: str, problem: LearningProblem) -> None:
    """A ``--model`` *name* means roll's shipped spec. When the store's newest model of
    that name was trained from another version of the spec (the user's edited copy), the
    name would silently score an older model: refused, naming both.

    Raises:
        SpecError: the newest version of the model has another code hash.
    """
    from roll_cli.data import is_name

    if not is_name(ref):
        return
    versions = store.model_versions(problem.name)
    if versions and versions[0][1].get("code_hash") != problem.code_hash:
        raise SpecError(f"--model {ref!r} is the learning spec shipped with roll ({problem.spec.file}), but the "
                        f"newest model {problem.name!r} in the store (v{versions[0][0]}) was trained from another "
                        f"version of it; give the spec file it was trained from, e.g. --model specs/learn/{ref}.yaml "
                        "(or the shipped file's path to score the shipped spec's model)")


def _rows(experiences: Sequence[Experience], automaton: str, run_id: int, plan: str) -> list[Any]:
    """Source rows (with their child rows) of the activations of ``automaton``."""
    from roll_cli.abstraction import row_from_experience

    by_parent: dict[int | None, list[Experience]] = {}
    for e in experiences:
        by_parent.setdefault(e.parent_key, []).append(e)

    def build(e: Experience) -> Any:
        kids = [build(c) for c in by_parent.get(e.key, [])]
        return row_from_experience(e, id=e.key, run_id=run_id, plan=plan, children=kids)

    return [build(e) for e in experiences if e.automaton == automaton]


def _baseline(expr: str, params: Sequence[str], functions: dict[str, Any]) -> Any:
    """A programmed function as a function of the problem's raw parameters: a bare name is
    called with as many leading parameters as it takes."""
    from roll_cli.expr import STDLIB, ExprEnv, compile_expr

    text = expr.strip()
    if text.isidentifier():
        f = functions.get(text)
        if f is None:
            raise SpecError(f"--baseline {text!r} is not a known function (known: {', '.join(sorted(functions))})")
        n = len(params) if f.max_args is None else min(len(params), f.max_args)
        text = f"{text}({', '.join(params[:n])})"
    env = ExprEnv(functions={**STDLIB, **{k: v for k, v in functions.items() if not v.needs_ctx}},
                  names=frozenset(params))
    return compile_expr(text, env, file="--baseline")


@dataclass(frozen=True)
class _Scored:
    """A scored model: its problem, the abstraction it learns from, the version, the model."""

    problem: LearningProblem
    abstraction: Abstraction
    version: int
    model: Any
    #: Several versions of this problem are scored together: the label names the version.
    qualified: bool = False

    def label(self, labels: Mapping[str, str]) -> str:
        """Its display name (``name@3`` when several versions of the problem are scored)."""
        name = labels.get(self.problem.name, self.problem.name)
        return f"{name}@{self.version}" if self.qualified else name


@dataclass(frozen=True)
class _Source:
    """What the evaluation runs record and compare: the raw automaton, its collect spec,
    the target and the first abstraction link that computes it (the actual values)."""

    automaton: str
    collect: Path
    target: str
    truth: Abstraction


def _load_models(store: ExperienceStore, models: Sequence[str]) -> list[_Scored]:
    """The newest model of each ``--model``, checked: a shipped name must mean the newest model.

    Raises:
        SpecError, LearningError: an unknown spec, a stale shipped name, no model.
    """
    from roll_cli.learning.functions import parse_selector
    from roll_cli.plan.parser import split_model_alias
    from roll_cli.stages.learn import model_for, problem_on_store

    refs = [split_model_alias(m) for m in models]  # NAME@3, FILE@pinned (docs/models.md)
    selectors = [parse_selector(alias, what=f"--model {ref}: model alias") for ref, alias in refs]
    problems = [problem_on_store(store, _resolve_model(ref)) for ref, _alias in refs]
    for (ref, alias), (p, _a) in zip(refs, problems, strict=True):
        if alias is None or alias == "newest":
            _check_shipped_is_newest(store, ref, p)
    scored = [_Scored(p, a, *model_for(store, p, selector=sel))
              for (p, a), sel in zip(problems, selectors, strict=True)]
    seen: dict[tuple[str, int], str] = {}
    for m, sc in zip(models, scored, strict=True):
        key = (sc.problem.name, int(sc.version))
        if key in seen:
            raise SpecError(f"--model {m!r} scores {sc.problem.name!r} v{sc.version} again (as --model {seen[key]!r} "
                            "does): give each version once")
        seen[key] = m
    names = [sc.problem.name for sc in scored]
    return [replace(sc, qualified=True) if names.count(sc.problem.name) > 1 else sc for sc in scored]


def _source(scored: Sequence[_Scored]) -> _Source:
    """The experience all models learn from, and the target's actual values.

    Raises:
        SpecError: no collect spec, or models that learn from different experiences.
    """
    first = scored[0]
    raw = first.abstraction.chain()[0]
    automaton, collect_path = raw.spec.source.automaton, raw.spec.source.collect
    if collect_path is None:
        raise SpecError(f"abstraction {raw.name!r} names no collect spec (source.collect); "
                        "evaluate needs it to record the tasks", file=raw.spec.file)
    for s in scored[1:]:
        if s.abstraction.chain()[0].spec.source.automaton != automaton:
            raise SpecError(f"models {first.problem.name!r} and {s.problem.name!r} learn from different experiences")
    # The actual target: the first link of the chain that computes it (before any
    # training-set filter of the later links).
    target = first.problem.spec.target
    truth = next((link for link in first.abstraction.chain() if target in link.feature_names), first.abstraction)
    return _Source(automaton, collect_path, target, truth)


@dataclass(frozen=True)
class _Runs:
    """The evaluation runs and what was fixed for them."""

    plan: str
    results: list[RunResult]
    baselines: list[tuple[str, Any]]
    held_out: HeldOutCheck


@dataclass(frozen=True)
class RunsOn:
    """Where the evaluation runs execute: ``jobs`` workers on ``executor`` (``local``: in
    this process with one job, else a process pool; ``ray``: Ray tasks), as a
    campaign's runs (:class:`roll_cli.stages.campaign.Fanout`)."""

    jobs: int = 1
    executor: str = "local"
    ray_address: str | None = None

    @property
    def parallel(self) -> bool:
        """Whether the runs leave this process."""
        return self.executor == "ray" or self.jobs > 1


@dataclass(frozen=True)
class EvaluationRuns:
    """What a worker needs to make a chunk of evaluation runs: plain data, paths
    absolute (a worker's working directory is not the driver's)."""

    plan_file: str
    plan_name: str | None
    world: str | None
    collect: str
    command: str
    lock_timeout: float | None = None


@dataclass(frozen=True)
class MadeRun:
    """An evaluation run a worker made and did not store: its result (run id 0, plain
    arguments) and its wall times. The driver stores it (:func:`_store_made`)."""

    result: RunResult
    started: datetime
    ended: datetime


class _HeldSink:
    """The sink of a worker's evaluation runs: nothing is written, the wall times are kept."""

    def __init__(self) -> None:
        self.started: list[datetime] = []
        self.ended: list[datetime] = []

    def register_specs(self, specs: Sequence[tuple[str, str, str, str]]) -> dict[str, int]:
        return {}

    def begin(self, info: RunInfo, started: datetime) -> int:
        self.started.append(started)
        return 0

    def finish(self, run_id: int, summary: RunSummary, experiences: Sequence[Experience],
               spec_ids: Mapping[str, int], ended: datetime) -> None:
        self.ended.append(ended)


def make_evaluation_runs(p: EvaluationRuns, store_url: str, seeds: Sequence[int]) -> list[MadeRun]:
    """A worker's task: the evaluation runs of ``seeds``, made in this process exactly as
    :func:`_run_evaluation` makes them in the driver (same plan, world, collect spec and
    learned functions of the plan, served from the store, read only), returned unstored."""
    from roll_cli.automata import AutomataListener
    from roll_cli.core.values import to_plain
    from roll_cli.store import open_store

    with open_store(store_url, readonly=True, lock_timeout=p.lock_timeout) as store:
        session = open_session(p.plan_file, world_file=p.world, learned=learned_functions_for(store, (), p.plan_file))
        try:
            specs = load_specs([p.collect], session)
            listener = AutomataListener(specs, functions=session.functions, fluents=session.world)
            sink = _HeldSink()
            results = execute(session, sink, p.plan_name, {}, seeds, automata=listener, store_experiences=False,
                              command=p.command)
        finally:
            session.close()
    out = []
    for r, t0, t1 in zip(results, sink.started, sink.ended, strict=True):
        s = r.summary  # read-only mappings (arguments, locals) are not picklable: plain dicts to the driver
        info = replace(s.info, args=to_plain(dict(s.info.args)))
        tasks = tuple(replace(t, args=dict(t.args), locals=dict(t.locals)) for t in s.tasks)
        out.append(MadeRun(replace(r, summary=replace(s, info=info, tasks=tasks)), t0, t1))
    return out


def _store_made(sink: StoreSink, made: MadeRun, plan_file: str) -> RunResult:
    """Store a worker's run as the driver's own run would be (its plan file as the
    driver names it); the result with its run id."""
    s = made.result.summary
    info = replace(s.info, plan_file=plan_file, args=MappingProxyType(dict(s.info.args)))
    tasks = tuple(replace(t, args=MappingProxyType(dict(t.args)), locals=MappingProxyType(dict(t.locals)))
                  for t in s.tasks)
    summary = replace(s, info=info, tasks=tasks)
    run_id = sink.begin(info, made.started)
    sink.finish(run_id, summary, (), {}, made.ended)
    return replace(made.result, run_id=run_id, summary=summary)


def _fan_out_runs(store: ExperienceStore, store_url: str, sink: StoreSink, p: EvaluationRuns,
                  seeds: Sequence[int], on: RunsOn) -> list[RunResult]:
    """The evaluation runs on ``on``'s workers, in chunks of seeds as a campaign's
    (:func:`roll_cli.stages.campaign.chunks_of`); the driver stores them in seed order
    as the chunks come back, so the stored runs (ids included) are those of the runs
    made here, whatever the executor and the number of workers."""
    from roll_cli.stages.campaign import Fanout, absolute, chunks_of, worker_url

    chunks = chunks_of(list(seeds), on.jobs)
    back: dict[int, list[MadeRun]] = {}
    results: list[RunResult] = []
    nxt = [0]  # the next chunk to store

    def on_result(k: int, made: list[MadeRun]) -> None:
        back[k] = made
        while nxt[0] in back:
            results.extend(_store_made(sink, m, p.plan_file) for m in back.pop(nxt[0]))
            nxt[0] += 1

    task = replace(p, plan_file=absolute(p.plan_file), world=None if p.world is None else absolute(p.world),
                   collect=absolute(p.collect))
    with Fanout(on.executor, on.jobs, on.ray_address, backend=store.backend,
                preload=("roll_cli.stages.evaluate",)) as fan:
        fan.run(make_evaluation_runs, [(task, worker_url(store_url), c) for c in chunks], on_result=on_result)
    if [r.summary.info.seed for r in results] != list(seeds):  # a worker's bug, never silently half an evaluation
        raise LearningError(f"the workers returned the runs of seeds {[r.summary.info.seed for r in results]}, "
                            f"not {list(seeds)}")
    return results


def _run_evaluation(store: ExperienceStore, scored: Sequence[_Scored], source: _Source, plan_file: str | Path, *,
                    plan_name: str | None, baselines: Sequence[str], runs: int, seed: int | None,
                    world_file: str | None, allow_training_runs: bool, command: str,
                    store_url: str, lock_timeout: float | None = None, on: RunsOn = RunsOn()) -> _Runs:
    """Check the baselines, the plan and the held-out seeds, then make the runs (their
    experiences are kept in memory, not stored: held-out data), here or on ``on``'s
    workers.

    Raises:
        TrainingRunsError: a run would repeat a training run (without ``allow_training_runs``).
    """
    from roll_cli.automata import AutomataListener

    session = open_session(plan_file, world_file=world_file,
                           learned=learned_functions_for(store, (), plan_file))  # the plan's `learned:`
    try:
        specs = load_specs([source.collect], session)
        base = [(b, _baseline(b, scored[0].problem.spec.params, session.functions)) for b in baselines]
        listener = AutomataListener(specs, functions=session.functions, fluents=session.world)
        plan = plan_name or session.library.default_plan
        first = DEFAULT_EVALUATION_SEED if seed is None else seed
        seeds = [first + i for i in range(runs)]
        args: dict[str, Any] = {}
        session.library.get(plan)  # an unknown --plan-name is a SpecError before the check
        held_out = check_held_out(store, [(s.problem.name, int(s.version)) for s in scored], plan=plan,
                                  world=session.world.name, seeds=seeds, args=args)
        if not held_out.clean and not allow_training_runs:
            raise TrainingRunsError(held_out.message())
        sink = StoreSink(store, tick=session.world.dt, rates=effective_rates(specs, session.world.dt))
        if not on.parallel:
            results = execute(session, sink, plan, args, seeds, automata=listener, store_experiences=False,
                              command=command)
        else:  # everything checked here (nothing run), then the runs on the workers
            execute(session, sink, plan, args, [], automata=listener, store_experiences=False, command=command)
    finally:
        session.close()
    if on.parallel:
        p = EvaluationRuns(plan_file=str(plan_file), plan_name=plan, world=world_file, collect=str(source.collect),
                           command=command, lock_timeout=lock_timeout)
        results = _fan_out_runs(store, store_url, sink, p, seeds, on)
    return _Runs(plan, results, base, held_out)


def _predict_run(r: RunResult, scored: Sequence[_Scored], source: _Source, done: _Runs,
                 labels: Mapping[str, str]) -> list[Prediction]:
    """What happened in one run's tasks and what each predictor said."""
    from roll_cli.learning import predict_rows

    rows = _rows(r.experiences, source.automaton, r.run_id, done.plan)
    actual = {ar.source_id: float(ar.features[source.target]) for ar in source.truth.apply(rows).rows}
    kept = [row for row in rows if row.id in actual]
    if not kept:
        return []
    preds: dict[str, list[float]] = {}
    for s in scored:
        preds[s.label(labels)] = [float(v) for v in predict_rows(s.problem, s.model, [k.columns for k in kept])]
    conversion = scored[0].problem.conversion
    for b, compiled in done.baselines:
        preds[labels.get(b, b)] = [float(compiled(conversion.args_from_columns(k.columns))) for k in kept]
    return [Prediction(r.run_id, k.id, actual[k.id], {n: v[i] for n, v in preds.items()}) for i, k in enumerate(kept)]


def _save(store: ExperienceStore, name: str, per_run: Mapping[int, Sequence[Prediction]], scored: Sequence[_Scored],
          done: _Runs, source: _Source, plan_file: str | Path, labels: Mapping[str, str],
          allow_training_runs: bool) -> list[int]:
    """Store the comparison, one evaluation per run; their ids."""
    held_out = done.held_out
    meta = {"models": {s.label(labels): {"problem": s.problem.name, "version": int(s.version)} for s in scored},
            "baselines": {labels.get(b, b): b for b, _c in done.baselines}, "plan": done.plan,
            "plan_file": str(plan_file), "seeds": [r.summary.info.seed for r in done.results],
            "target": source.target, "automaton": source.automaton,
            "allow_training_runs": bool(allow_training_runs), "held_out": held_out.clean,
            "repeated_training_runs": [r.to_json() for r in held_out.repeats],
            "unchecked": list(held_out.unknown)}
    return [store.save_evaluation(name, run_id, [
        {"experience": x.experience_key, "actual": x.actual, **x.predicted} for x in preds], meta)
        for run_id, preds in per_run.items()]


def evaluate(models: Sequence[str], plan_file: str | Path, store_url: str, *, plan_name: str | None = None,
             baselines: Sequence[str] = (), runs: int = 1, seed: int | None = None,
             world_file: str | None = None, names: dict[str, str] | None = None,
             evaluation_name: str | None = None, lock_timeout: float | None = None,
             allow_training_runs: bool = False, command: str = "evaluate", jobs: int = 1,
             executor: str = "local", ray_address: str | None = None) -> EvaluateResult:
    """Run ``plan`` ``runs`` times and score each model and baseline on its tasks.

    Args:
        models: Learning spec files (or names of the learning specs shipped with roll).
        plan_file: The plan to run.
        store_url: The store with the models; runs and evaluations are written to it.
        plan_name: The plan in the file (default: its first).
        baselines: Programmed functions (names or expressions over the first model's
            function parameters), e.g. ``programmed_navigation_time``.
        runs: Evaluation runs (seeds ``seed``, ``seed+1``, ...). Their experiences are
            held in memory until they are scored (bounded by ``runs``).
        seed: The first seed (default :data:`DEFAULT_EVALUATION_SEED`).
        world_file: The world layout.
        names: Display names of the predictors (model name or baseline -> label).
        evaluation_name: Name the evaluation is stored under (default: the models' names).
        allow_training_runs: Score even on runs that repeat a scored model's training
            runs, or when its training runs cannot be known; stored in the evaluation's meta.
        command: The roll command that makes the runs, stored with each run
            (``experiment`` when figure 7 evaluates).
        jobs, executor, ray_address: Where the runs execute, as a campaign's runs
            (``roll collect --jobs --executor --ray-address``): with one local job in
            this process; else in chunks of seeds on a process pool or on Ray. Run
            ``i``'s seed is ``seed + i`` whichever worker makes it; workers return their
            runs and this process stores them in seed order, so the stored runs and
            evaluations do not depend on the executor or the number of workers.

    Raises:
        TrainingRunsError: an evaluation run would repeat a training run of a scored
            model version (or its training runs are unknown), without
            ``allow_training_runs``; found before any run, nothing is written.
        SpecError, LearningError, StoreError: bad input (specs, models, plan, baselines),
            found before any run, and nothing is written then. A plan whose runs record
            no task of the learning problem's automaton raises LearningError after the
            runs: those runs are complete and stay stored as runs (not as experience).
    """
    from roll_cli.stages.campaign import check_executor, check_shared_store
    from roll_cli.store import open_store

    if not models:
        raise SpecError("give at least one --model")
    on = RunsOn(jobs, executor, ray_address)
    check_executor(executor, jobs)  # bad options, or Ray missing: exit 2 before the store is opened
    if on.parallel:
        check_shared_store(store_url)
    labels = dict(names or {})
    store = open_store(store_url, create=False, lock_timeout=lock_timeout)
    try:
        scored = _load_models(store, models)
        source = _source(scored)
        done = _run_evaluation(store, scored, source, plan_file, plan_name=plan_name, baselines=baselines, runs=runs,
                               seed=seed, world_file=world_file, allow_training_runs=allow_training_runs,
                               command=command, lock_timeout=lock_timeout, on=on, store_url=store_url)
        per_run = {r.run_id: preds for r in done.results if (preds := _predict_run(r, scored, source, done, labels))}
        predictions = [x for preds in per_run.values() for x in preds]
        if not predictions:
            raise LearningError(f"the evaluation runs of {done.plan!r} produced no {source.automaton!r} experience "
                                "to compare")
        n_train = {s.label(labels): int(_meta_n(store, s.problem.name, s.version)) for s in scored}
        scores = [score(n, [x.predicted[n] for x in predictions], [x.actual for x in predictions], n_train.get(n))
                  for n in predictions[0].predicted]
        ev_name = evaluation_name or "+".join(s.problem.name for s in scored)
        ev_ids = _save(store, ev_name, per_run, scored, done, source, plan_file, labels, allow_training_runs)
        return EvaluateResult(plan=done.plan, runs=done.results, predictors=scores, predictions=predictions,
                              evaluation_ids=ev_ids, held_out=done.held_out, allow_training_runs=allow_training_runs)
    finally:
        store.close()


def _meta_n(store: ExperienceStore, name: str, version: int) -> int:
    """How many rows a model version trained on."""
    m = store.model(name, version)
    return int(m.metrics.get("n_train", len(m.trained_on)))
