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
from roll_cli.evaluation.figure7 import (
    ARTIFICIAL,
    NATURAL,
    PROGRAMMED,
    Claim,
    Row,
    check_claims,
    plot,
    report,
    write_csv,
)

SPEC = Path("specs/navigation_time.yaml")
ABSTRACTIONS = (Path("specs/abstract/navigation_natural.yaml"), Path("specs/abstract/navigation_artificial.yaml"))
MODELS = {NATURAL: Path("specs/learn/navigation_time_natural.yaml"),
          ARTIFICIAL: Path("specs/learn/navigation_time_artificial.yaml")}
BASELINE = "programmed_navigation_time"
PLANS = {"set-the-table": Path("plans/set_table.yaml"), "cook-pasta": Path("plans/cook_pasta.yaml")}
ARTIFICIAL_PLAN = Path("plans/random_navigation.yaml")


@dataclass
class Figure7Result:
    """The measured rows, the checked claims and where the outputs are."""

    rows: list[Row]
    claims: list[Claim]
    out: Path
    wall_s: float
    seeds: list[int] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {
            "out": str(self.out), "wall_s": round(self.wall_s, 1), "seeds": self.seeds,
            "claims": [{"number": c.number, "claim": c.text, "measured": c.measured, "pass": c.passed}
                       for c in self.claims],
            "rows": [asdict(r) for r in self.rows],
        }

    def table(self) -> Any:
        """The claims as a rich table."""
        from rich.table import Table

        t = Table(title=f"Figure 7 claims (seeds {', '.join(map(str, self.seeds))}; {self.wall_s:.0f} s)")
        t.add_column("#")
        t.add_column("claim")
        t.add_column("measured")
        t.add_column("result")
        for c in self.claims:
            t.add_row(str(c.number), c.text, c.measured, "[green]PASS[/]" if c.passed else "[red]FAIL[/]")
        return t


def plan_for(iteration: int, switch_at: int) -> str:
    """The household plan of an iteration."""
    return "set-the-table" if iteration <= switch_at else "cook-pasta"


def _collect_artificial(store: str, seed: int, n: int) -> int:
    from roll_cli.stages.run import collect

    res = collect([SPEC], ARTIFICIAL_PLAN, store, runs=1, seed=seed, args={"n": n})
    return sum(len(r.experiences) for r in res.runs)


def run_seed(seed: int, *, iterations: int, switch_at: int, out: Path, artificial: int = 30,
             parallel_artificial: bool = False,
             on_iteration: Callable[[int, int], None] | None = None) -> list[Row]:
    """The whole protocol for one seed, on its own fresh store. Returns its rows."""
    from roll_cli.stages.abstract import abstract
    from roll_cli.stages.evaluate import evaluate
    from roll_cli.stages.learn import learn
    from roll_cli.stages.run import collect

    db = seed_store(out, seed)
    db.parent.mkdir(parents=True, exist_ok=True)
    _replace_seed_store(db)
    store = str(db)
    rows: list[Row] = []
    base = 10_000 * seed
    pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) if parallel_artificial else None
    try:
        for i in range(1, iterations + 1):
            plan = plan_for(i, switch_at)
            fut: Future[int] | None = None
            if pool is not None:
                fut = pool.submit(_collect_artificial, store, base + 1000 + i, artificial)
            collect([SPEC], PLANS[plan], store, runs=1, seed=base + i)
            if fut is not None:
                fut.result()
            else:
                _collect_artificial(store, base + 1000 + i, artificial)
            for a in ABSTRACTIONS:
                abstract(a, store)
            n_train = {name: learn(spec, store).n_rows for name, spec in MODELS.items()}
            ev = evaluate([str(MODELS[NATURAL]), str(MODELS[ARTIFICIAL])], PLANS[plan], store,
                          baselines=[BASELINE], seed=base + 2000 + i,
                          names={"navigation_time_natural": NATURAL, "navigation_time_artificial": ARTIFICIAL,
                                 BASELINE: PROGRAMMED},
                          evaluation_name="figure7")
            for name in (PROGRAMMED, NATURAL, ARTIFICIAL):
                rows.append(Row(seed, i, plan, name, n_train.get(name, 0), ev.score(name).mae))
            if on_iteration is not None:
                on_iteration(seed, i)
    finally:
        if pool is not None:
            pool.shutdown()
    return rows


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
    regular file (:mod:`roll_cli.core.outputs`)."""
    from roll_cli.core.outputs import OutputError, OutputPolicy, check_outputs
    from roll_cli.store.engine import inspect_sqlite_file

    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is not a directory")
    policy = OutputPolicy(force)
    check_outputs([out / "figure7.csv", out / "figure7.png", out / "report.md"], policy, what="result file")
    for s in seeds:
        db = seed_store(out, s)
        check_outputs([db], policy, what="seed store")
        inspect_sqlite_file(db)  # refuses a file that is not a roll store, even with --force


def _worker(seed: int, kwargs: dict[str, Any], queue: Any) -> list[Row]:
    return run_seed(seed, on_iteration=lambda s, i: queue.put((s, i)), **kwargs)


def figure7(seeds: Sequence[int], *, iterations: int = 30, switch_at: int = 15, out: Path = Path("data/results/figure7"),
            jobs: int = 2, artificial: int = 30, force: bool = False,
            on_iteration: Callable[[int, int], None] | None = None) -> Figure7Result:
    """Run the protocol for every seed and write ``figure7.csv``, ``figure7.png`` and
    ``report.md`` to ``out``.

    With ``jobs`` > 1, seeds run in parallel processes; with one seed, the artificial
    collection of each iteration runs in a second process beside the natural one (two
    collectors on one store). ``on_iteration(seed, iteration)`` is called after each
    iteration (for progress display).
    """
    tick = on_iteration or (lambda s, i: None)
    seeds = list(dict.fromkeys(seeds))
    out = Path(out)
    check_figure7_outputs(seeds, out, force=force)
    t0 = time.perf_counter()
    kwargs = {"iterations": iterations, "switch_at": switch_at, "out": out, "artificial": artificial}
    rows: list[Row] = []
    total = iterations * len(seeds)
    if jobs > 1 and len(seeds) > 1:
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
                for f in futs:
                    rows.extend(f.result())
    else:
        for s in seeds:
            rows.extend(run_seed(s, parallel_artificial=jobs > 1, on_iteration=tick, **kwargs))
    claims = check_claims(rows, switch_at=switch_at, iterations=iterations)
    wall = time.perf_counter() - t0
    policy = OutputPolicy(force)
    with atomic_path(out / "figure7.csv", policy, what="result file") as tmp:
        write_csv(rows, tmp)
    with atomic_path(out / "figure7.png", policy, what="result file") as tmp:
        plot(rows, tmp, switch_at=switch_at if iterations > switch_at else None)
    header = (f"`roll experiment figure7 --seeds {','.join(map(str, seeds))} --iterations {iterations} "
              f"--switch-at {switch_at} --jobs {jobs}`: {wall:.0f} s wall on this machine.")
    with atomic_path(out / "report.md", policy, what="result file") as tmp:
        report(rows, claims, tmp, header=header)
    return Figure7Result(rows=rows, claims=claims, out=out, wall_s=wall, seeds=seeds)
