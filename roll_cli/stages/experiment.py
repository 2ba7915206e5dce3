"""``roll experiment figure7``: the paper's evaluation (section 4), through the same
stages as a user would run them: collect, abstract, learn and evaluate, on the store.

One iteration, exactly as the paper:

1. run the current household plan, collecting natural navigation experience with
   ``specs/navigation_time.yaml`` (``roll collect``);
2. collect artificial experience: ``random-navigation`` with 30 generated goals, with
   the same, unchanged spec (``roll collect``);
3. train two regression trees, one on all natural and one on all artificial experience
   so far (``roll abstract`` + ``roll learn``, same features and learner settings);
4. run the current plan again and compare both trees and the programmed function with
   the actual durations of its navigation tasks (``roll evaluate``).

Iterations ``1..switch_at`` run ``set-the-table``, later ones ``cook-pasta``. Each seed
has its own store (``OUT/stores/seed-N.db``), so seeds can run in parallel. Seeds of the
runs are derived, never picked: natural ``10000*seed + i``, artificial
``10000*seed + 1000 + i``, evaluation ``10000*seed + 2000 + i``.

**Claim 3's second reading.** At iteration ``switch_at + 1``, before step 1 adds the
first cooking run to the training set, the iteration-``switch_at`` trees are scored on
that iteration's evaluation run (the same seed, so the same run: the world is
deterministic per seed, and the check is recorded as ``replayed``). These rows go to
``second-reading.csv``, not to ``figure7.csv``: they are not a point of the protocol's
figure (docs/figure7.md).

**Robustness.** Over several seeds, ``report.md``, the terminal table and ``--json``
give per claim on how many seeds it holds and the pooled ratio with a bootstrap
interval over seeds (:mod:`roll_cli.evaluation.robustness`).
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from roll_cli.core.outputs import OutputPolicy, atomic_path
from roll_cli.data import shipped
from roll_cli.evaluation.figure7 import (
    ARTIFICIAL,
    NATURAL,
    PROGRAMMED,
    Claim,
    Row,
    check_claims,
    plot,
    report,
    second_reading,
    write_csv,
)
from roll_cli.evaluation.robustness import ClaimRobustness, robustness, robustness_markdown

# The protocol's specs and plans: the ones shipped with roll (package data), wherever
# roll runs from.
SPEC = shipped("specs", "navigation_time.yaml")
ABSTRACTIONS = (shipped("specs", "abstract/navigation_natural.yaml"),
                shipped("specs", "abstract/navigation_artificial.yaml"))
MODELS = {NATURAL: shipped("specs", "learn/navigation_time_natural.yaml"),
          ARTIFICIAL: shipped("specs", "learn/navigation_time_artificial.yaml")}
BASELINE = "programmed_navigation_time"
PLANS = {"set-the-table": shipped("plans", "set_table.yaml"), "cook-pasta": shipped("plans", "cook_pasta.yaml")}
ARTIFICIAL_PLAN = shipped("plans", "random_navigation.yaml")
#: The second reading's rows (iteration-``switch_at`` trees on iteration ``switch_at + 1``).
SECOND_READING_CSV = "second-reading.csv"


@dataclass
class Figure7Result:
    """The measured rows, the checked claims and where the outputs are."""

    rows: list[Row]
    claims: list[Claim]
    out: Path
    wall_s: float
    seeds: list[int] = field(default_factory=list)
    command: str = ""
    #: Claim 3's second reading: the iteration-``switch_at`` trees on iteration
    #: ``switch_at + 1``'s evaluation run (empty without iterations after the switch).
    second_rows: list[Row] = field(default_factory=list)
    second: Claim | None = None
    #: Per claim over the seeds (and ``3b``, the second reading).
    robustness: list[ClaimRobustness] = field(default_factory=list)
    #: Seeds whose second-reading evaluation did not replay the protocol's run exactly.
    not_replayed: list[int] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """Whether every claim passed (``--strict`` exits 1 when not)."""
        return all(c.passed for c in self.claims)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {
            "out": str(self.out), "wall_s": round(self.wall_s, 1), "seeds": self.seeds, "command": self.command,
            "passed": self.passed,
            "claims": [{"number": c.number, "claim": c.text, "measured": c.measured, "pass": c.passed}
                       for c in self.claims],
            "second_reading": None if self.second is None else {
                "claim": self.second.label, "text": self.second.text, "measured": self.second.measured,
                "pass": self.second.passed, "replayed": not self.not_replayed,
                "rows": [asdict(r) for r in self.second_rows]},
            "robustness": [r.to_json() for r in self.robustness],
            "rows": [asdict(r) for r in self.rows],
        }

    def table(self) -> Any:
        """The claims as a rich table; with several seeds followed by
        :meth:`robustness_table`."""
        from rich.console import Group

        if len(self.seeds) > 1 and self.robustness:
            return Group(self.claims_table(), self.robustness_table())
        return self.claims_table()

    def claims_table(self) -> Any:
        """The claims (and claim 3's second reading) as a rich table."""
        from rich.table import Table

        t = Table(title=f"Figure 7 claims (seeds {', '.join(map(str, self.seeds))}; {self.wall_s:.0f} s)")
        t.add_column("#")
        t.add_column("claim")
        t.add_column("measured")
        t.add_column("result")
        for c in [*self.claims, *([self.second] if self.second is not None else [])]:
            t.add_row(c.label, c.text, c.measured, "[green]PASS[/]" if c.passed else "[red]FAIL[/]")
        return t

    def robustness_table(self) -> Any:
        """Per claim over the seeds, as a rich table (80 columns)."""
        from rich.table import Table

        t = Table(title=f"robustness over {len(self.seeds)} seeds (bootstrap 90 % interval over seeds)")
        for col in ("#", "ratio tested", "holds on", "pooled", "90 % interval"):
            t.add_column(col)
        for r in self.robustness:
            style = "green" if r.holds == r.seeds else "red" if r.holds == 0 else "yellow"
            t.add_row(r.label, f"{r.ratio_name} {r.test}", f"[{style}]{r.holds} of {r.seeds}[/]",
                      f"{r.pooled_ratio:.2f}", f"{r.ci_low:.2f}–{r.ci_high:.2f}")
        return t


def plan_for(iteration: int, switch_at: int) -> str:
    """The household plan of an iteration."""
    return "set-the-table" if iteration <= switch_at else "cook-pasta"


def _actuals(ev: Any) -> list[float]:
    """The actual durations of an evaluation's tasks, in order."""
    return [p.actual for p in ev.predictions]


def _collect_artificial(store: str, seed: int, n: int, world: str | None = None) -> int:
    from roll_cli.stages.run import collect

    res = collect([SPEC], ARTIFICIAL_PLAN, store, runs=1, seed=seed, args={"n": n}, command="experiment",
                  trace=False, world_file=world)
    return sum(c["activations"] for c in res.counts().values())


@dataclass
class SeedRows:
    """One seed's rows: the protocol's, and claim 3's second reading's."""

    rows: list[Row]
    second: list[Row] = field(default_factory=list)
    #: Whether the second reading's evaluation run gave the same actual durations as the
    #: protocol's evaluation run of that iteration (True when there is none).
    replayed: bool = True


def run_seed(seed: int, *, iterations: int, switch_at: int, out: Path, artificial: int = 30,
             parallel_artificial: bool = False, world: str | None = None,
             on_iteration: Callable[[int, int], None] | None = None, artificial_on: str = "process") -> SeedRows:
    """The whole protocol for one seed, on its own fresh store, in ``world`` (a layout
    file, a shipped world's name, ``toy``; ``None``: the default kitchen) for every
    stage, with claim 3's second reading at iteration ``switch_at + 1`` (module doc).
    Returns its rows.

    With ``parallel_artificial``, each iteration's step 2 (the artificial collection)
    runs beside step 1 (the natural one), on the same store, in a second process that
    lives as long as the seed: a one-process pool (``artificial_on="process"``), or a
    Ray actor (``"ray"``, when this runs in a Ray task itself; the actor takes no CPU of
    its own: the seed's task reserved two)."""
    from roll_cli.stages.abstract import abstract
    from roll_cli.stages.evaluate import evaluate
    from roll_cli.stages.learn import learn
    from roll_cli.stages.run import collect

    db = seed_store(out, seed)
    db.parent.mkdir(parents=True, exist_ok=True)
    _replace_seed_store(db)
    store = str(db)
    rows: list[Row] = []
    second: list[Row] = []
    before_actuals: list[float] | None = None
    replayed = True
    names = {"navigation_time_natural": NATURAL, "navigation_time_artificial": ARTIFICIAL, BASELINE: PROGRAMMED}
    base = 10_000 * seed
    pool = (ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"))
            if parallel_artificial and artificial_on != "ray" else None)
    beside = _artificial_actor() if parallel_artificial and artificial_on == "ray" else None
    try:
        for i in range(1, iterations + 1):
            plan = plan_for(i, switch_at)
            if i == switch_at + 1 and i > 1:
                # the second reading: the trees of iteration switch_at, before any cooking run
                pre = evaluate([str(MODELS[NATURAL]), str(MODELS[ARTIFICIAL])], PLANS[plan], store,
                               baselines=[BASELINE], seed=base + 2000 + i, command="experiment", world_file=world,
                               names=names, evaluation_name="figure7-second-reading")
                before_actuals = _actuals(pre)
                for name in (PROGRAMMED, NATURAL, ARTIFICIAL):
                    sc = pre.score(name)
                    second.append(Row(seed, i, plan, name, sc.n_train or 0, sc.mae))
            fut: Future[int] | None = None
            ref: Any = None
            if pool is not None:
                fut = pool.submit(_collect_artificial, store, base + 1000 + i, artificial, world)
            elif beside is not None:
                ref = beside.collect.remote(store, base + 1000 + i, artificial, world)
            try:
                collect([SPEC], PLANS[plan], store, runs=1, seed=base + i, command="experiment", trace=False,
                        world_file=world)
            except BaseException:
                if ref is not None:
                    _ray_module().cancel(ref, force=True)
                raise
            if fut is not None:
                fut.result()
            elif ref is not None:
                _ray_module().get(ref)
            else:
                _collect_artificial(store, base + 1000 + i, artificial, world)
            for a in ABSTRACTIONS:
                abstract(a, store)
            n_train = {name: learn(spec, store).n_rows for name, spec in MODELS.items()}
            ev = evaluate([str(MODELS[NATURAL]), str(MODELS[ARTIFICIAL])], PLANS[plan], store,
                          baselines=[BASELINE], seed=base + 2000 + i, command="experiment", world_file=world,
                          names=names, evaluation_name="figure7")
            if before_actuals is not None and i == switch_at + 1:
                replayed = before_actuals == _actuals(ev)
            for name in (PROGRAMMED, NATURAL, ARTIFICIAL):
                rows.append(Row(seed, i, plan, name, n_train.get(name, 0), ev.score(name).mae))
            if on_iteration is not None:
                on_iteration(seed, i)
    finally:
        if pool is not None:
            pool.shutdown()
        if beside is not None:
            _ray_module().kill(beside)
    return SeedRows(rows, second, replayed)


def _ray_module() -> Any:
    import ray

    return ray


class ArtificialCollector:
    """Step 2 of a seed's iterations, as a Ray actor: one process for the seed's whole
    protocol, so its imports and world load are paid once, not per iteration (Ray stops
    an idle task worker beyond its CPU count within a second: as tasks, every step 2
    started a fresh process, measured 6 processes for 2 seeds x 3 iterations)."""

    def collect(self, store: str, seed: int, n: int, world: str | None) -> int:
        """One artificial collection (:func:`_collect_artificial`)."""
        return _collect_artificial(store, seed, n, world)


def _artificial_actor() -> Any:
    """A seed's :class:`ArtificialCollector` (in the seed's Ray task). It reserves no CPU
    (the seed's task reserved two) and is not restarted: a dead one fails the seed's
    task, which Ray then retries from a fresh store only if its own worker died."""
    return _ray_module().remote(num_cpus=0, max_restarts=0)(ArtificialCollector).remote()


def seed_store(out: Path, seed: int) -> Path:
    """The store file of one seed's protocol run under ``out``."""
    return out / "stores" / f"seed-{seed}.db"


def _replace_seed_store(db: Path) -> None:
    """Remove the store an earlier ``figure7`` left at ``db`` (the caller was given
    ``--force``, or it does not exist); anything that is not a roll store is refused."""
    from roll_cli.core.errors import StoreError
    from roll_cli.store.engine import FileState, inspect_sqlite_file, remove_if_unused

    if inspect_sqlite_file(db) is FileState.MISSING and not any(
            Path(f"{db}{s}").exists() for s in ("-wal", "-shm", "-journal")):
        return
    if not remove_if_unused(db):
        raise StoreError("another process has this store open; not replacing it", file=str(db))


def check_figure7_outputs(seeds: Sequence[int], out: Path, *, force: bool) -> None:
    """Refuse (exit 2, before any work) when ``out`` already holds results and ``force``
    is not given, or holds something in their place that is not a roll store or a
    regular file (:mod:`roll_cli.core.outputs`), or a ``report.html`` roll did not write
    (``--force`` or not: :func:`roll_cli.report.figure7_html.check_figure7_html`)."""
    from roll_cli.core.outputs import OutputError, OutputPolicy, check_outputs
    from roll_cli.report.figure7_html import check_figure7_html
    from roll_cli.store.engine import inspect_sqlite_file

    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is not a directory")
    policy = OutputPolicy(force)
    check_outputs([out / "figure7.csv", out / "figure7.png", out / "report.md", out / "report.html",
                   out / SECOND_READING_CSV], policy,
                  what="result file")
    check_figure7_html(out / "report.html", policy)
    for s in seeds:
        db = seed_store(out, s)
        check_outputs([db], policy, what="seed store")
        inspect_sqlite_file(db)  # refuses a file that is not a roll store, even with --force


def _worker(seed: int, kwargs: dict[str, Any], queue: Any) -> SeedRows:
    return run_seed(seed, on_iteration=lambda s, i: queue.put((s, i)), **kwargs)


def run_seed_task(seed: int, kwargs: dict[str, Any], queue: Any) -> SeedRows:
    """One seed's protocol as a Ray task; each iteration done is put to ``queue``."""
    return run_seed(seed, on_iteration=lambda s, i: queue.put((s, i)), **kwargs)


def _seeds_on_ray(seeds: Sequence[int], kwargs: dict[str, Any], *, jobs: int, address: str | None,
                  tick: Callable[[int, int], None]) -> list[SeedRows]:
    """Every seed as a Ray task (:class:`roll_cli.stages.campaign.Fanout`). With
    ``jobs`` at least twice the seeds, each seed's step 2 runs beside its step 1 in an
    actor of the seed's (:class:`ArtificialCollector`) and the seed's task reserves two
    CPUs (so at most ``jobs // 2`` seeds at a time); else one CPU, at most ``jobs`` seeds
    at a time, each seed's steps in turn (the local executor's rule too: the second
    process only where a CPU is left). The seeds' stores are SQLite files under
    ``--out``: a cluster with a node on another host is refused, as for a campaign (D100). A seed
    whose worker died is retried once, from a fresh store."""
    from roll_cli.stages.campaign import Fanout, absolute

    world = kwargs.get("world")
    beside = jobs >= 2 * len(seeds)
    kw = {**kwargs, "out": Path(kwargs["out"]).resolve(), "world": None if world is None else absolute(world),
          "parallel_artificial": beside, "artificial_on": "ray"}
    results: dict[int, SeedRows] = {}
    with Fanout("ray", jobs, address, backend="sqlite") as fan:
        from ray.util.queue import Queue

        queue = Queue(actor_options={"num_cpus": 0})
        try:
            def poll() -> None:
                for s, i in fan.drain(queue):
                    tick(s, i)

            fan.run(run_seed_task, [(s, kw, queue) for s in seeds], on_result=results.__setitem__, on_poll=poll,
                    retries=1, cpus=2 if beside else 1)
            poll()
        finally:
            queue.shutdown()
    return [results[k] for k in range(len(seeds))]


#: ``--out`` of ``roll experiment figure7`` unless given (left out of the report's command).
DEFAULT_OUT = Path("data/results/figure7")
#: Most seeds one ``figure7`` may run (each is the whole protocol).
MAX_SEEDS = 1000
#: Largest seed (the runs' seeds are derived from it: ``10000 * seed + ...``).
MAX_SEED = 10**9


def parse_seeds(text: str) -> list[int]:
    """``--seeds``: comma-separated seeds and inclusive ranges, e.g. ``1-10`` or
    ``1,3,5-7``; each seed once, in the order given.

    Raises:
        SpecError: not such a list, a seed outside ``0..MAX_SEED``, a range that runs
            backwards, or more than :data:`MAX_SEEDS` seeds.
    """
    import re

    from roll_cli.core.errors import SpecError

    seeds: dict[int, None] = {}
    parts = [p.strip() for p in text.split(",")]
    if not any(parts):
        raise SpecError("--seeds names no seed (e.g. --seeds 1-10 or --seeds 1,3,5-7)")
    for part in parts:
        if not part:
            continue
        m = re.fullmatch(r"(\d{1,10})(?:\s*-\s*(\d{1,10}))?", part)
        if m is None:
            raise SpecError(f"--seeds: {part[:20]!r} is not a seed or a range of seeds "
                            "(non-negative integers, e.g. 1-10 or 1,3,5-7)")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        if b < a:
            raise SpecError(f"--seeds: range {part!r} runs backwards (write {b}-{a})")
        if b > MAX_SEED:
            raise SpecError(f"--seeds: seed {b} is larger than {MAX_SEED}")
        if b - a + 1 + len(seeds) > MAX_SEEDS:
            raise SpecError(f"--seeds names more than {MAX_SEEDS} seeds")
        seeds.update(dict.fromkeys(range(a, b + 1)))
    return list(seeds)


def format_seeds(seeds: Sequence[int]) -> str:
    """Seeds as ``--seeds`` takes them, with runs of three or more consecutive seeds as
    ranges: ``[1, 2, 3, 7]`` gives ``1-3,7``."""
    out: list[str] = []
    i = 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        if j - i >= 2:
            out.append(f"{seeds[i]}-{seeds[j]}")
        else:
            out.extend(str(s) for s in seeds[i:j + 1])
        i = j + 1
    return ",".join(out)


def figure7_command(seeds: Sequence[int], *, iterations: int, switch_at: int, artificial: int, jobs: int,
                    world: str | None = None, out: Path = DEFAULT_OUT, strict: bool = False,
                    executor: str = "local") -> str:
    """The ``roll experiment figure7`` command line that reproduces a run: every option
    that changes what is computed or how it exits, ``--world``, ``--out`` and
    ``--executor`` when not the defaults (``--force``, ``--json`` and ``--ray-address``
    change neither, and are left out)."""
    import shlex

    words = ["roll", "experiment", "figure7", "--seeds", format_seeds(seeds), "--iterations", str(iterations),
             "--switch-at", str(switch_at), "--artificial", str(artificial), "--jobs", str(jobs)]
    if world is not None:
        words += ["--world", world]
    if executor != "local":
        words += ["--executor", executor]
    if Path(out) != DEFAULT_OUT:
        words += ["--out", str(out)]
    if strict:
        words.append("--strict")
    return shlex.join(words)


def _check_world(world: str | None) -> None:
    """Load ``world`` once before any work (a bad ``--world`` is exit 2, nothing written)."""
    if world is None:
        return
    from roll_cli.stages.session import open_world

    open_world(world).close()


def figure7(seeds: Sequence[int], *, iterations: int = 30, switch_at: int = 15, out: Path = DEFAULT_OUT,
            jobs: int = 2, artificial: int = 30, force: bool = False, world: str | None = None,
            strict: bool = False, on_iteration: Callable[[int, int], None] | None = None,
            executor: str = "local", ray_address: str | None = None) -> Figure7Result:
    """Run the protocol for every seed and write ``figure7.csv``, ``figure7.png`` and
    ``report.md`` to ``out``.

    With ``jobs`` > 1, seeds run in parallel processes; with one seed, the artificial
    collection of each iteration runs in a second process beside the natural one (two
    collectors on one store). With ``executor="ray"`` the seeds are Ray tasks (at most
    ``jobs`` at a time, on the cluster at ``ray_address`` / ``RAY_ADDRESS`` or a local
    one) and, with ``jobs`` > 1, each iteration's artificial collection is a Ray task
    beside the natural one; ``figure7.csv`` is the local executor's, byte for byte (each
    seed's runs, rows and models depend on its seed alone). ``world`` (a layout file, a shipped world's name or
    ``toy``; ``None``: the default kitchen) is passed to every stage.
    ``on_iteration(seed, iteration)`` is called after each iteration (for progress
    display). A failed claim is reported, not raised: ``strict`` only goes into the
    report's command (the CLI exits 1 with ``--strict`` when
    :attr:`Figure7Result.passed` is false).
    """
    from roll_cli.stages.campaign import check_executor

    tick = on_iteration or (lambda s, i: None)
    seeds = list(dict.fromkeys(seeds))
    out = Path(out)
    check_executor(executor, jobs)  # bad options, or Ray missing: exit 2 before any work
    check_figure7_outputs(seeds, out, force=force)
    _check_world(world)
    t0 = time.perf_counter()
    kwargs = {"iterations": iterations, "switch_at": switch_at, "out": out, "artificial": artificial,
              "world": world}
    results: list[SeedRows] = []
    total = iterations * len(seeds)
    if executor == "ray":
        results = _seeds_on_ray(seeds, kwargs, jobs=jobs, address=ray_address, tick=tick)
    elif jobs > 1 and len(seeds) > 1:
        ctx = mp.get_context("spawn")
        with ctx.Manager() as manager:
            queue = manager.Queue()
            with ProcessPoolExecutor(min(jobs, len(seeds)), mp_context=ctx) as pool:
                futs = [pool.submit(_worker, s, kwargs, queue) for s in seeds]
                done = 0
                while done < total:
                    if any(f.done() and f.exception() is not None for f in futs):
                        break  # a worker failed: its exception is raised below
                    try:
                        s, i = queue.get(timeout=1.0)
                    except Exception:  # queue.Empty through the manager proxy
                        continue
                    done += 1
                    tick(s, i)
                results = [f.result() for f in futs]
    else:
        results = [run_seed(s, parallel_artificial=jobs > 1, on_iteration=tick, **kwargs) for s in seeds]
    rows = [r for res in results for r in res.rows]
    second_rows = [r for res in results for r in res.second]
    not_replayed = [s for s, res in zip(seeds, results, strict=True) if not res.replayed]
    claims = check_claims(rows, switch_at=switch_at, iterations=iterations)
    second = second_reading(rows, second_rows, switch_at=switch_at)
    robust = robustness(rows, second_rows, switch_at=switch_at, iterations=iterations)
    wall = time.perf_counter() - t0
    policy = OutputPolicy(force)
    with atomic_path(out / "figure7.csv", policy, what="result file") as tmp:
        write_csv(rows, tmp)
    if second_rows:
        with atomic_path(out / SECOND_READING_CSV, policy, what="result file") as tmp:
            write_csv(second_rows, tmp)
    with atomic_path(out / "figure7.png", policy, what="result file") as tmp:
        plot(rows, tmp, switch_at=switch_at if iterations > switch_at else None)
    command = figure7_command(seeds, iterations=iterations, switch_at=switch_at, artificial=artificial, jobs=jobs,
                              world=world, out=out, strict=strict, executor=executor)
    header = f"`{command}`: {wall:.0f} s wall on this machine."
    notes = _notes(second, robust, not_replayed, switch_at)
    with atomic_path(out / "report.md", policy, what="result file") as tmp:
        report(rows, claims, tmp, header=header, exit_note=_exit_note(claims, strict), notes=lambda: notes)
    from roll_cli.report.figure7_html import write_figure7_html

    write_figure7_html(out, policy)  # report.html beside report.md, read from the files just written
    return Figure7Result(rows=rows, claims=claims, out=out, wall_s=wall, seeds=seeds, command=command,
                         second_rows=second_rows, second=second, robustness=robust, not_replayed=not_replayed)


def _notes(second: Claim | None, robust: Sequence[ClaimRobustness], not_replayed: Sequence[int],
           switch_at: int) -> str:
    """``report.md``'s sections after the claims: claim 3's second reading, and the
    robustness over seeds."""
    parts: list[str] = []
    if second is not None:
        replay = ("the same run as the protocol's evaluation run of that iteration (identical actual durations)"
                  if not not_replayed else
                  f"NOT an exact replay of the protocol's evaluation run for seed(s) "
                  f"{', '.join(map(str, not_replayed))}")
        parts += ["## Claim 3, second reading (not the protocol's figure)", "",
                  f"The paper's sentence: the tree \"only trained with experience from the set the table plan\" "
                  f"presented with the new plan. In the protocol, step 1 of iteration {switch_at + 1} already "
                  f"trains on one cooking run before the evaluation (claim 3 above). This second reading scores "
                  f"the iteration-{switch_at} trees on iteration {switch_at + 1}'s evaluation run, "
                  f"{replay}; rows in `{SECOND_READING_CSV}`.", "",
                  f"- 3b. {second.text}: {second.measured}: "
                  f"{'holds' if second.passed else 'does not hold'} (pooled over the seeds).", ""]
    if robust:
        n = robust[0].seeds
        parts += [f"## Robustness over {n} seed{'s' if n != 1 else ''}", "",
                  "Per claim: on how many seeds it holds (checked on each seed's rows alone), the pooled ratio "
                  "(all seeds' rows, as in the claims table), and a 90 % percentile bootstrap interval of the "
                  "pooled ratio over seeds (2000 resamples of the seeds with replacement, bootstrap seed 0).",
                  "", robustness_markdown(robust)]
    return "\n".join(parts)


def _exit_note(claims: Sequence[Claim], strict: bool) -> str:
    failed = [c.number for c in claims if not c.passed]
    said = f"claim(s) {', '.join(map(str, failed))} failed" if failed else "every claim passed"
    if strict:
        return f"Exit code: {1 if failed else 0} ({said}; with --strict a failed claim exits 1)."
    return (f"Exit code: 0 ({said}; the claims are reported, not enforced: with --strict a failed claim "
            "exits 1).")
