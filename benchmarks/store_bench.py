"""Store benchmarks: bulk write throughput and flattened retrieval, SQLite and PostgreSQL.

``python -m benchmarks.store_bench`` (or ``make bench``) prints:

* data values per second written through ``ExperienceStore.finish_run`` (which also
  encodes the values, and writes the run's tasks and experience rows) versus a raw
  ``executemany`` of the same, already encoded, data rows into the same table with the
  driver itself (sqlite3 / psycopg) in the same process; the ratio's floor is 0.7;
* the median time to retrieve the flattened table of 10,000 activations (floor on
  SQLite: < 0.3 s).

PostgreSQL is measured when ``$ROLL_BENCH_PG`` (default
``postgresql+psycopg://postgres@127.0.0.1:5432/test``) is reachable; it works in a
scratch schema it drops afterwards.
"""

from __future__ import annotations

import os
import sqlite3
import tempfile
import time
import uuid
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from benchmarks.common import stat
from roll_cli.core.enums import DataEvent, RunStatus, TaskKind, TaskStatus
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary, TaskRecord
from roll_cli.core.values import encode_value

PG_DEFAULT = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
SPEC_HASH = "bench-spec"


def make_run(n_exp: int, per_exp: int, key0: int = 1) -> tuple[RunSummary, list[Experience]]:
    """A run summary and ``n_exp`` root activations with ``per_exp`` data values each.

    Data mix: 2 numeric begin/end values, one pose, the rest numeric interval samples.
    """
    info = RunInfo(plan="bench", plan_file=None, world="kitchen", seed=0)
    tasks = (TaskRecord(1, None, "/bench", TaskKind.PLAN, "bench", None, {}, TaskStatus.SUCCEEDED, None, None,
                        0.0, float(n_exp)),)
    exps = []
    for i in range(n_exp):
        data = [Datum("x", DataEvent.BEGIN, float(i), float(i) * 0.5),
                Datum("pose", DataEvent.BEGIN, float(i), Pose(i * 0.1, 1.0, 0.0, 0.3)),
                Datum("ok", DataEvent.END, i + 1.0, bool(i % 2))]
        for s in range(max(per_exp - 3, 0)):
            data.append(Datum("dist", DataEvent.INTERVAL, i + s * 0.01, 1.0 / (s + 1), seq=s))
        exps.append(Experience(key=key0 + i, automaton="go", spec_hash=SPEC_HASH, parent_key=None, occurrence=i,
                               task_id=1, t_begin=float(i), t_end=i + 1.0, outcome=TaskStatus.SUCCEEDED,
                               data=tuple(data)))
    summary = RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=float(n_exp), ticks=n_exp * 10, tasks=tasks)
    return summary, exps


def encoded_rows(exps: list[Experience], id0: int = 1) -> list[tuple[Any, ...]]:
    """The data rows of ``exps`` as the store encodes them (experience ids from ``id0``)."""
    rows = []
    for i, e in enumerate(exps):
        for d in e.data:
            kind, num, text = encode_value(d.value)
            rows.append((id0 + i, d.name, d.event.value, d.seq, d.t, kind.value, num, text))
    return rows


def _median(fn: Callable[[], float], repeat: int) -> float:
    return stat([fn() for _ in range(repeat)]).median


def bench_write(url: str, raw_insert: Callable[[list[tuple[Any, ...]]], float], n_exp: int = 2000,
                per_exp: int = 50, repeat: int = 5) -> dict[str, float]:
    """Values per second through finish_run vs. the raw driver's executemany."""
    from roll_cli.store import open_store

    store = open_store(url)
    try:
        spec = store.register_spec("experience", "bench", SPEC_HASH, "bench")
        summary, exps = make_run(n_exp, per_exp)
        n_values = sum(len(e.data) for e in exps)

        def ours() -> float:
            run_id = store.begin_run(summary.info, datetime.now(UTC))
            t0 = time.perf_counter()
            store.finish_run(run_id, summary, exps, {SPEC_HASH: spec}, datetime.now(UTC))
            return time.perf_counter() - t0

        rows = encoded_rows(exps)
        t_ours: list[float] = []
        t_raw: list[float] = []
        for _ in range(repeat):  # interleaved, so machine noise hits both alike
            t_ours.append(ours())
            t_raw.append(raw_insert(rows))
    finally:
        store.close()
    so, sr = stat(t_ours), stat(t_raw)
    return {"values": n_values, "ours_per_s": n_values / so.median, "raw_per_s": n_values / sr.median,
            "ratio": sr.median / so.median, "ratio_best": sr.lo / so.lo}


def bench_flatten(url: str, n_exp: int = 10_000, per_exp: int = 6, repeat: int = 5) -> dict[str, float]:
    """Seconds to flatten ``n_exp`` activations (``per_exp`` values each)."""
    from roll_cli.store import open_store

    store = open_store(url)
    try:
        spec = store.register_spec("experience", "bench", SPEC_HASH, "bench")
        summary, exps = make_run(n_exp, per_exp)
        run_id = store.begin_run(summary.info, datetime.now(UTC))
        store.finish_run(run_id, summary, exps, {SPEC_HASH: spec}, datetime.now(UTC))

        def once() -> float:
            t0 = time.perf_counter()
            cols, rows = store.flatten("go", run_id=run_id)
            dt = time.perf_counter() - t0
            assert len(rows) == n_exp, len(rows)
            return dt

        return {"activations": n_exp, "values": n_exp * per_exp, "seconds": _median(once, repeat)}
    finally:
        store.close()


_SQLITE_DDL = ("CREATE TABLE data_values (id INTEGER PRIMARY KEY, experience_id INTEGER NOT NULL, name VARCHAR "
               "NOT NULL, event VARCHAR(16) NOT NULL, seq INTEGER NOT NULL, t FLOAT NOT NULL, kind VARCHAR(8) "
               "NOT NULL, num FLOAT, text TEXT)")
_INSERT_COLS = "(experience_id, name, event, seq, t, kind, num, text)"


def sqlite_raw(path: Path) -> Callable[[list[tuple[Any, ...]]], float]:
    """A raw sqlite3 executemany into an equivalent table (same pragmas, same index)."""
    con = sqlite3.connect(path, isolation_level=None)
    con.execute("PRAGMA journal_mode = WAL")
    con.execute("PRAGMA synchronous = NORMAL")
    con.execute(_SQLITE_DDL)
    con.execute("CREATE INDEX ix_dv_exp ON data_values (experience_id)")

    def run(rows: list[tuple[Any, ...]]) -> float:
        t0 = time.perf_counter()
        con.execute("BEGIN IMMEDIATE")
        con.executemany(f"INSERT INTO data_values {_INSERT_COLS} VALUES (?, ?, ?, ?, ?, ?, ?, ?)", rows)
        con.execute("COMMIT")
        return time.perf_counter() - t0

    return run


def pg_raw(base: str, schema: str) -> Callable[[list[tuple[Any, ...]]], float]:
    """A raw psycopg executemany into an equivalent table in ``schema``."""
    import psycopg
    from sqlalchemy.engine import make_url

    u = make_url(base)
    con = psycopg.connect(host=u.host, port=u.port or 5432, user=u.username, password=u.password,
                          dbname=u.database, options=f"-csearch_path={schema}")
    with con.cursor() as cur:
        cur.execute("CREATE TABLE raw_values (id BIGSERIAL PRIMARY KEY, experience_id BIGINT NOT NULL, name "
                    "VARCHAR NOT NULL, event VARCHAR(16) NOT NULL, seq INTEGER NOT NULL, t FLOAT NOT NULL, "
                    "kind VARCHAR(8) NOT NULL, num FLOAT, text TEXT)")
        cur.execute("CREATE INDEX ix_rv_exp ON raw_values (experience_id)")
    con.commit()

    def run(rows: list[tuple[Any, ...]]) -> float:
        t0 = time.perf_counter()
        with con.cursor() as cur:
            cur.executemany(f"INSERT INTO raw_values {_INSERT_COLS} VALUES (%s, %s, %s, %s, %s, %s, %s, %s)", rows)
        con.commit()
        return time.perf_counter() - t0

    return run


def _pg_schema(base: str) -> tuple[Any, str] | None:
    import sqlalchemy as sa

    try:
        eng = sa.create_engine(base, connect_args={"connect_timeout": 3})
        schema = f"roll_bench_{uuid.uuid4().hex[:8]}"
        with eng.begin() as c:
            c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
            c.execute(sa.text(f'CREATE SCHEMA "{schema}_raw"'))
        return eng, schema
    except Exception as exc:
        print(f"postgresql: skipped ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})")
        return None


def main() -> None:
    """Run the benchmarks and print the figures."""
    import sqlalchemy as sa

    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        w = bench_write(str(Path(tmp) / "w.db"), sqlite_raw(Path(tmp) / "raw.db"))
        f = bench_flatten(str(Path(tmp) / "f.db"))
        results["sqlite"] = (w, f)
    base = os.environ.get("ROLL_BENCH_PG", PG_DEFAULT)
    got = _pg_schema(base)
    if got is not None:
        eng, schema = got
        try:
            url = f"{base}?options=-csearch_path%3D{schema}"
            w = bench_write(url, pg_raw(base, f"{schema}_raw"))
            with eng.begin() as c:
                c.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
                c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
            f = bench_flatten(url)
            results["postgresql"] = (w, f)
        finally:
            with eng.begin() as c:
                c.execute(sa.text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
                c.execute(sa.text(f'DROP SCHEMA IF EXISTS "{schema}_raw" CASCADE'))
            eng.dispose()
    for backend, (w, f) in results.items():
        print(f"{backend}: write {w['values']:,} data values: finish_run {w['ours_per_s']:,.0f}/s, raw executemany "
              f"{w['raw_per_s']:,.0f}/s (medians), ratio {w['ratio']:.2f}, best-of {w['ratio_best']:.2f} (floor 0.70)")
        print(f"{backend}: flatten {f['activations']:,} activations ({f['values']:,} values): {f['seconds']:.3f} s median"
              + (" (floor < 0.300 s)" if backend == "sqlite" else ""))


if __name__ == "__main__":
    main()
