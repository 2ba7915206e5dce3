"""Scaling: the costs that should stay flat as a store grows, at 1x, 3x and 9x a base size.

``python -m benchmarks.scaling_bench [--quick]`` (or ``make bench``) prints, for SQLite
and PostgreSQL, each cost at each size and the growth ratio 9x/1x (the floor for a flat
cost: <= 1.3):

* collect per run, and the write gap (the store's ``begin_run`` + ``finish_run`` of a
  run: what stands between two runs): real one-run ``roll collect`` calls (in-process,
  the stage function) of ``random-navigation`` in the kitchen into each store; the gap
  also over the last (up to) 10 replayed runs of each store's build, interleaved;
* incremental ``roll abstract`` of ``navigation`` with 150 new activations, and with none;
* ``roll learn`` of ``navigation_time`` per training row;
* a warm learned-function call (``navigation_time``) with 1, 50 and 400 stored model
  versions, beside the estimator's own checked ``predict`` on one sample;
* the peak RSS of ``roll store export -a navigation`` (a fresh process).

How the stores are built: one real base collect (``random-navigation``, 30 navigations
a run, the kitchen world, seeds from 1; 2 runs, ``--quick`` 1) records what it hands the store (the specs it
registers, each run's summary and experiences, the built-in robot path included); the
stores of 1x, 3x and 9x the base size (20 runs; ``--quick``: 10) are filled by replaying
those runs through ``begin_run``/``finish_run`` with new seeds, cycling through them.
Building a 9x store by simulation would take far longer than ``make bench`` may. The
measurements themselves add runs (the collects and 5 runs of new activations); the build
leaves room for them, so each store holds its size's runs (the table's header says how
many at the end). Each size gets a fresh SQLite file and a fresh PostgreSQL schema
(``$ROLL_BENCH_PG``; skipped with a printed line if PostgreSQL is down; ``ANALYZE``d
after the build, as autovacuum would have been by then: see :func:`_analyze`). The sizes are
measured side by side: each repetition measures every size in turn.

The incremental-abstraction figure is repeated on the same store: after each
measurement the rows it wrote are deleted and its watermark put back (bench-only SQL on
the scratch store), so every repetition sees the same store and the same 150 new rows.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import statistics
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
PG_DEFAULT = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
SPEC = REPO / "specs" / "navigation_time.yaml"
PLAN = REPO / "plans" / "random_navigation.yaml"
ABSTRACT = REPO / "specs" / "abstract" / "navigation.yaml"
LEARN = REPO / "specs" / "learn" / "navigation_time.yaml"
NAVS = 30  # navigations per run, as in the issue
FLOOR = 1.3
SIZES = (1, 3, 9)
VERSIONS = (1, 50, 400)


@dataclasses.dataclass
class Recorded:
    """What a real collect handed the store: registered specs and finished runs."""

    specs: list[tuple[str, str, str, str]] = dataclasses.field(default_factory=list)
    runs: list[tuple[Any, list[Any]]] = dataclasses.field(default_factory=list)  # (summary, experiences)


@contextlib.contextmanager
def _capturing(rec: Recorded) -> Iterator[None]:
    """Record every ``register_spec`` and ``finish_run`` of this process's stores."""
    from roll_cli.store import ExperienceStore

    reg, fin = ExperienceStore.register_spec, ExperienceStore.finish_run

    def register_spec(self: Any, kind: str, name: str, content_hash: str, text: str) -> int:
        if (kind, name, content_hash, text) not in rec.specs:
            rec.specs.append((kind, name, content_hash, text))
        return reg(self, kind, name, content_hash, text)

    def finish_run(self: Any, run_id: int, summary: Any, experiences_: Any, *args: Any, **kw: Any) -> Any:
        rec.runs.append((summary, list(experiences_)))
        return fin(self, run_id, summary, experiences_, *args, **kw)

    ExperienceStore.register_spec = register_spec  # type: ignore[method-assign]
    ExperienceStore.finish_run = finish_run  # type: ignore[method-assign]
    try:
        yield
    finally:
        ExperienceStore.register_spec = reg  # type: ignore[method-assign]
        ExperienceStore.finish_run = fin  # type: ignore[method-assign]


@contextlib.contextmanager
def _timing_writes(out: list[float]) -> Iterator[None]:
    """Append the seconds of each ``begin_run`` and each ``finish_run`` to ``out``."""
    from roll_cli.store import ExperienceStore

    beg, fin = ExperienceStore.begin_run, ExperienceStore.finish_run

    def timed(fn: Callable[..., Any]) -> Callable[..., Any]:
        def call(self: Any, *args: Any, **kw: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(self, *args, **kw)
            finally:
                out.append(time.perf_counter() - t0)
        return call

    ExperienceStore.begin_run = timed(beg)  # type: ignore[method-assign]
    ExperienceStore.finish_run = timed(fin)  # type: ignore[method-assign]
    try:
        yield
    finally:
        ExperienceStore.begin_run = beg  # type: ignore[method-assign]
        ExperienceStore.finish_run = fin  # type: ignore[method-assign]


def base_collect(url: str, runs: int) -> Recorded:
    """A real collect of ``runs`` runs of random-navigation, recorded."""
    from roll_cli.stages.run import collect

    rec = Recorded()
    with _capturing(rec):
        res = collect([SPEC], PLAN, url, runs=runs, seed=1, args={"n": NAVS})
    if res.succeeded != runs:
        raise RuntimeError(f"base collect: {res.succeeded} of {runs} runs succeeded")
    return rec


def replay(url: str, rec: Recorded, n_runs: int, seed0: int) -> None:
    """Store ``n_runs`` copies of the recorded runs (cycling) with seeds from ``seed0``."""
    from roll_cli.store import open_store

    with open_store(url) as st:
        for kind, name, h, text in rec.specs:
            st.register_spec(kind, name, h, text)
        for i in range(n_runs):
            summary, exps = rec.runs[i % len(rec.runs)]
            info = dataclasses.replace(summary.info, seed=seed0 + i)
            now = datetime.now(UTC)
            rid = st.begin_run(info, now)
            st.finish_run(rid, dataclasses.replace(summary, info=info), exps, None, now)


def _analyze(url: str) -> None:
    """PostgreSQL: ``ANALYZE`` the freshly built store, as autovacuum would have long
    since done for a store that grew over months. Without it the planner's statistics
    are those of the empty tables, and a lookup of a few experiences' data values becomes
    a scan of the whole table in primary-key order (measured: 15 ms instead of 0.5 ms at
    148,000 values): a property of a store built in seconds (see BENCHMARKS.md)."""
    if not url.startswith("postgresql"):
        return
    import sqlalchemy as sa

    eng = sa.create_engine(url)
    try:
        with eng.connect() as c:
            c.execution_options(isolation_level="AUTOCOMMIT").execute(sa.text("ANALYZE"))
    finally:
        eng.dispose()


def _runs(url: str) -> int:
    from roll_cli.store import open_store

    with open_store(url) as st:
        return len(st.runs())


def _med(xs: list[float]) -> float:
    return statistics.median(xs)


def measure_collect(url: str, seed: int) -> tuple[float, float]:
    """(seconds of the run, its write gap) of a real in-process one-run collect into
    ``url``: the run from its start (``on_start``: the world and specs are loaded) to
    its result; the gap is the store's ``finish_run`` of it plus ``begin_run`` of it (what
    stands between two runs of a longer collect)."""
    from roll_cli.stages.run import collect

    marks: list[float] = []
    writes: list[float] = []
    with _timing_writes(writes):
        collect([SPEC], PLAN, url, runs=1, seed=seed, args={"n": NAVS},
                on_start=lambda: marks.append(time.perf_counter()),
                on_run=lambda _r: marks.append(time.perf_counter()))
    return marks[1] - marks[0], sum(writes)


def measure_replay_gap(url: str, rec: Recorded, seed0: int, n: int) -> float:
    """Median seconds of ``begin_run`` + ``finish_run`` of ``n`` replayed runs."""
    writes: list[float] = []
    with _timing_writes(writes):
        replay(url, rec, n, seed0)
    return _med([a + b for a, b in zip(writes[0::2], writes[1::2], strict=True)])


def _rollback(url: str, name: str, content_hash: str, watermark: int | None) -> None:
    """Delete the abstract rows written after ``watermark`` and put the watermark back."""
    import sqlalchemy as sa

    from roll_cli.store import open_store

    with open_store(url) as st, st.engine.begin() as c:
        wm = -1 if watermark is None else int(watermark)
        c.execute(sa.text("DELETE FROM abstract_rows WHERE abstraction = :a AND content_hash = :h AND source_id > :w"),
                  {"a": name, "h": content_hash, "w": wm})
        if watermark is None:
            c.execute(sa.text("DELETE FROM abstract_state WHERE abstraction = :a AND content_hash = :h"),
                      {"a": name, "h": content_hash})
        else:
            c.execute(sa.text("UPDATE abstract_state SET watermark = :w WHERE abstraction = :a AND content_hash = :h"),
                      {"a": name, "h": content_hash, "w": wm})


def prepare_abstract(url: str, rec: Recorded, seed0: int) -> int | None:
    """Bring ``navigation`` up to date, then store 150 new activations (5 runs of 30)
    for it; the watermark to roll back to."""
    from roll_cli.stages.abstract import abstract

    mark = abstract(ABSTRACT, url).watermark
    replay(url, rec, 150 // NAVS, seed0)
    return mark


def measure_abstract(url: str, mark: int | None) -> tuple[float, float, int]:
    """(seconds of ``roll abstract`` with the 150 new activations, seconds with nothing
    new, rows written); then back to ``mark``."""
    from roll_cli.stages.abstract import abstract

    t0 = time.perf_counter()
    r = abstract(ABSTRACT, url)
    new = time.perf_counter() - t0
    t0 = time.perf_counter()
    again = abstract(ABSTRACT, url)
    none = time.perf_counter() - t0
    assert again.written == 0 and again.total == r.total
    _rollback(url, r.name, r.content_hash, mark)
    return new, none, r.written


def measure_learn(url: str) -> tuple[float, int]:
    """(seconds of ``roll learn``, training rows)."""
    from roll_cli.stages.learn import learn

    t0 = time.perf_counter()
    rows = learn(LEARN, url).n_rows
    return time.perf_counter() - t0, rows


def base_model(url: str) -> bytes:
    """The skops bytes of a model ``roll learn`` trains on the base store."""
    from roll_cli.stages.learn import learn
    from roll_cli.store import open_store

    res = learn(LEARN, url)
    with open_store(url) as st:
        return bytes(st.model(res.name, res.version).blob)


class WarmCall:
    """A learned function on one store, with its model versions saved to order."""

    def __init__(self, url: str, blob: bytes) -> None:
        from roll_cli.core.geometry import Pose
        from roll_cli.learning import LearnedFunction
        from roll_cli.stages.learn import learned_functions_on_store, problem_on_store
        from roll_cli.store import open_store

        self.store = open_store(url)
        self.problem, _ = problem_on_store(self.store, LEARN)
        f = learned_functions_on_store(self.store, [LEARN])[self.problem.spec.function].fn
        assert isinstance(f, LearnedFunction)
        self.f = f
        self.blob = blob
        self.versions = 0
        self.args = (Pose(0.5, 0.5, 0.0, 0.0), Pose(2.0, 1.5, 0.0, 1.0), False)

    def save_up_to(self, n: int) -> None:
        """Save model versions until there are ``n``; warm the function on the newest."""
        p = self.problem
        while self.versions < n:
            self.store.save_model(p.name, p.content_hash, self.blob, {}, [], {"code_hash": p.code_hash})
            self.versions += 1
        self.f(None, *self.args)
        assert self.f.last_version == n, (self.f.last_version, n)

    def time(self, n_calls: int) -> float:
        """Seconds per warm call over ``n_calls`` calls."""
        f, args = self.f, self.args
        t0 = time.perf_counter()
        for _ in range(n_calls):
            f(None, *args)
        return (time.perf_counter() - t0) / n_calls

    def time_predict(self, n_calls: int) -> float:
        """Seconds per checked ``predict`` of the cached estimator on one sample."""
        import numpy as np

        found = self.f.model()
        assert found is not None
        est, x = found[1], np.asarray([[1.8, 0.6, 1.0, 0.0, 0.5, 0.5, 2.0, 1.5]])
        t0 = time.perf_counter()
        for _ in range(n_calls):
            est.predict(x)
        return (time.perf_counter() - t0) / n_calls

    def close(self) -> None:
        """Close the store."""
        self.store.close()


def measure_export(url: str, tmp: Path) -> float:
    """Peak RSS (MB) of ``roll store export -a navigation`` in a fresh process."""
    from benchmarks.export_bench import peak

    out = tmp / f"export-{uuid.uuid4().hex[:6]}.csv"
    mb, _ = peak("module", "roll_cli.cli.app", "store", "export", "-a", "navigation", "--store", url,
                 "--out", str(out))
    out.unlink(missing_ok=True)
    return mb


def measure_all(urls: dict[int, str], rec: Recorded, blob: bytes, base: int, quick: bool,
                tmp: Path) -> dict[int, dict[str, float]]:
    """Every figure on fresh stores of ``size * base`` replayed runs; the sizes side by
    side (each repetition measures every size in turn, so drift hits all alike). The
    warm call is measured before ``roll learn``, so the stores hold exactly 1, 50 and
    400 versions then."""
    reps = 2 if quick else 3
    collects = 1 if quick else 2
    lists: dict[int, dict[str, list[float]]] = {s: {} for s in urls}

    def add(size: int, key: str, v: float) -> None:
        lists[size].setdefault(key, []).append(v)

    g = min(10, (base - collects - 150 // NAVS) // 2)
    for size, url in urls.items():
        # the measurements add `collects` runs and 5 runs of new activations: with them
        # the store holds size * base runs; its last g runs time the write gap
        replay(url, rec, size * base - collects - 150 // NAVS - g, seed0=100)
        _analyze(url)
    for i in range(g):
        for size, url in urls.items():
            add(size, "replay_gap_s", measure_replay_gap(url, rec, 100_000 + i, 1))
    for r in range(collects):
        for size, url in urls.items():
            run_s, gap = measure_collect(url, 10_000 + r)
            add(size, "collect_s", run_s)
            add(size, "gap_s", gap)
    marks = {size: prepare_abstract(url, rec, 50_000) for size, url in urls.items()}
    for _ in range(reps + 1):
        for size, url in urls.items():
            new, none, written = measure_abstract(url, marks[size])
            add(size, "abstract_new_s", new)
            add(size, "abstract_none_s", none)
            add(size, "abstract_new_rows", written)
    calls = {size: WarmCall(url, blob) for size, url in urls.items()}
    n_calls = 300 if quick else 1000
    try:
        for v in VERSIONS:
            for c in calls.values():
                c.save_up_to(v)
            for _ in range(9):
                for size, c in calls.items():
                    add(size, f"call@{v}", c.time(n_calls))
        for _ in range(9):
            for size, c in calls.items():
                add(size, "predict", c.time_predict(n_calls))
    finally:
        for c in calls.values():
            c.close()
    for _ in range(reps):
        for size, url in urls.items():
            secs, rows = measure_learn(url)
            add(size, "learn_s", secs)
            add(size, "learn_rows", rows)
            add(size, "learn_row_s", secs / rows)
    for size, url in urls.items():
        add(size, "export_mb", measure_export(url, tmp))
        add(size, "runs", float(_runs(url)))
    return {size: {**{k: _med(v) for k, v in d.items()}, **{f"{k}_min": min(v) for k, v in d.items()},
                   **{f"{k}_n": float(len(v)) for k, v in d.items()}} for size, d in lists.items()}


ROWS: tuple[tuple[str, str, float, str, bool], ...] = (
    # key, label, scale, unit, flat (held to the floor)
    ("collect_s", "collect per run", 1.0, "s", True),
    ("gap_s", "write gap between runs", 1e3, "ms", True),
    ("replay_gap_s", "  the same, replayed runs", 1e3, "ms", True),
    ("abstract_new_s", "abstract, 150 new activations", 1e3, "ms", True),
    ("abstract_none_s", "abstract, nothing new", 1e3, "ms", True),
    ("learn_s", "learn (whole command)", 1.0, "s", False),
    ("learn_row_s", "learn per training row", 1e6, "us", True),
    ("call@1", "warm call, 1 version", 1e3, "ms", True),
    ("call@50", "warm call, 50 versions", 1e3, "ms", True),
    ("call@400", "warm call, 400 versions", 1e3, "ms", True),
    ("predict", "  tree's own predict, 1 sample", 1e3, "ms", False),
    ("export_mb", "export peak RSS", 1.0, "MB", True),
)


def table(backend: str, base: int, figs: dict[int, dict[str, float]]) -> list[str]:
    """The results as a Markdown table (one row per cost; 9x/1x, and 'ok' at the floor)."""
    sizes = sorted(figs)
    head = " | ".join(f"{s}x ({int(figs[s]['runs'])} runs)" for s in sizes)
    lines = [f"| {backend} (medians) | {head} | 9x/1x |", "|---|" + "---:|" * (len(sizes) + 1)]
    for key, label, scale, unit, flat in ROWS:
        vals = [figs[s][key] for s in sizes]
        digits = 3 if unit in ("ms", "s") else 1
        cells = " | ".join(f"{v * scale:.{digits}f} {unit}" for v in vals)
        ratio = vals[-1] / vals[0] if vals[0] else float("nan")
        mark = ("" if not flat else " ok" if ratio <= FLOOR else " OVER")
        lo = [figs[s][f"{key}_min"] for s in sizes]
        best = f" (best-of {lo[-1] / lo[0]:.2f})" if figs[sizes[0]][f"{key}_n"] > 1 and lo[0] else ""
        lines.append(f"| {label} | {cells} | {ratio:.2f}{mark}{best} |")
    extra = figs[sizes[-1]]
    lines.append("| (training rows; new rows abstracted) | "
                 + " | ".join(f"{int(figs[s]['learn_rows'])}; {int(figs[s]['abstract_new_rows'])}" for s in sizes)
                 + " | |")
    lines.append(f"| warm call 400/1 versions at 9x | | | {extra['call@400'] / extra['call@1']:.2f} |")
    return lines


def _pg(base: str) -> Any:
    import sqlalchemy as sa

    try:
        eng = sa.create_engine(base, connect_args={"connect_timeout": 3})
        with eng.connect():
            pass
        return eng
    except Exception as exc:
        print(f"postgresql: skipped ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})")
        return None


@contextlib.contextmanager
def _stores(backend: str, tmp: Path, pg: Any, pg_base: str) -> Iterator[dict[int, str]]:
    """A fresh store per size: SQLite files, or PostgreSQL schemas dropped afterwards."""
    import sqlalchemy as sa

    if backend == "sqlite":
        yield {size: str(tmp / f"scale-{size}x.db") for size in SIZES}
        return
    schemas = {size: f"roll_scale_{size}x_{uuid.uuid4().hex[:8]}" for size in SIZES}
    with pg.begin() as c:
        for schema in schemas.values():
            c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield {size: f"{pg_base}?options=-csearch_path%3D{schema}" for size, schema in schemas.items()}
    finally:
        with pg.begin() as c:
            for schema in schemas.values():
                c.execute(sa.text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))


def main(argv: list[str] | None = None) -> dict[str, dict[int, dict[str, float]]]:
    """Build the stores, measure, print the tables; returns the figures."""
    args = sys.argv[1:] if argv is None else argv
    quick = "--quick" in args
    base = 10 if quick else 20
    t_all = time.perf_counter()
    results: dict[str, dict[int, dict[str, float]]] = {}
    with tempfile.TemporaryDirectory(prefix="roll-scale-") as d:
        tmp = Path(d)
        t0 = time.perf_counter()
        n_base = 1 if quick else 2
        rec = base_collect(str(tmp / "base.db"), n_base)
        blob = base_model(str(tmp / "base.db"))
        print(f"base collect: {n_base} real run(s) of random-navigation (kitchen, {NAVS} navigations each) in "
              f"{time.perf_counter() - t0:.1f} s; stores of {', '.join(str(s * base) for s in SIZES)} runs "
              "replay them", flush=True)
        pg_base = os.environ.get("ROLL_BENCH_PG", PG_DEFAULT)
        pg = _pg(pg_base)
        for backend in ("sqlite", "postgresql"):
            if backend == "postgresql" and pg is None:
                continue

            with _stores(backend, tmp, pg, pg_base) as urls:
                results[backend] = measure_all(urls, rec, blob, base, quick, tmp)
            print("\n".join(table(backend, base, results[backend])), flush=True)
            print(flush=True)
        if pg is not None:
            pg.dispose()
    print(f"scaling bench: {time.perf_counter() - t_all:.0f} s wall (floor for a flat cost: 9x/1x <= {FLOOR}; "
          "warm call floor on SQLite: <= 0.1 ms at 400 versions)")
    return results


if __name__ == "__main__":
    main()
