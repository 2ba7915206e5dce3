"""Benchmarks of the whole pipeline: CLI start, collection overhead, storage against
logging everything, and the Figure 7 protocol's wall time.

Run: ``.venv/bin/python -m benchmarks.pipeline_bench``, or all figures with ``make bench``.
"""

from __future__ import annotations

import glob
import os
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import ratio_stat, side_by_side, stat

REPO = Path(__file__).resolve().parents[1]
ALL_SPECS = sorted(glob.glob(str(REPO / "specs" / "*.yaml")))


def cli_start(reps: int = 15) -> dict[str, Any]:
    """Wall time of ``roll --help`` against a bare ``python -c pass``."""
    roll = [sys.executable, "-m", "roll_cli.cli.app", "--help"]
    bare = [sys.executable, "-c", "pass"]
    times = side_by_side({"roll": lambda: subprocess.run(roll, capture_output=True, check=True),
                          "python": lambda: subprocess.run(bare, capture_output=True, check=True)}, reps)
    return {"roll --help": stat(times["roll"]), "python -c pass": stat(times["python"])}


def collection_overhead(reps: int = 9) -> dict[str, Any]:
    """The wall time of a set-the-table run with all shipped specs attached against the
    same run (same seed) with none, interleaved. Both runs are stored (the run, its task
    tree and, with specs, its experiences) in one SQLite store; loading the world, the
    plans and the specs happens once, before timing."""
    from roll_cli.automata import AutomataListener
    from roll_cli.stages.run import execute, load_specs, spec_rows
    from roll_cli.stages.session import StoreSink, open_session
    from roll_cli.store import open_store

    tmp = Path(tempfile.mkdtemp(prefix="roll-bench-"))
    store = open_store(str(tmp / "overhead.db"))
    sink = StoreSink(store)
    session = open_session(REPO / "plans" / "set_table.yaml")
    try:
        specs = load_specs(ALL_SPECS, session)
        rows = spec_rows(specs)
        listener = AutomataListener(specs, functions=session.functions, fluents=session.world)

        def with_specs() -> None:
            execute(session, sink, "set-the-table", {}, [1], automata=listener, specs=rows)

        def without() -> None:
            execute(session, sink, "set-the-table", {}, [1])

        with_specs(), without()  # warm caches
        times = side_by_side({"all specs": with_specs, "no specs": without}, reps)
    finally:
        session.close()
        store.close()
    return {"all specs": stat(times["all specs"]), "no specs": stat(times["no specs"]),
            "ratio": ratio_stat(times["all specs"], times["no specs"]), "specs": len(ALL_SPECS)}


def _db_bytes(path: Path) -> int:
    """Bytes of stored records (table and index payloads, from SQLite's dbstat), which,
    unlike the file size, do not move in whole pages."""
    with sqlite3.connect(path) as c:
        c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        (n,) = c.execute("SELECT coalesce(sum(payload), 0) FROM dbstat").fetchone()
    return int(n)


def storage_vs_record_all() -> dict[str, Any]:
    """Bytes one set-the-table run adds to a SQLite store: everything logged at every tick
    (``roll run --record-all``) against the navigation-time spec and all shipped specs.
    Each figure is the store's record payload minus that of the same run with no spec."""
    from roll_cli.stages.run import collect, run

    tmp = Path(tempfile.mkdtemp(prefix="roll-bytes-"))
    plan = REPO / "plans" / "set_table.yaml"
    base, nav, allp, rec = (tmp / n for n in ("base.db", "nav.db", "all.db", "rec.db"))
    collect([], plan, str(base), seed=1)
    collect([REPO / "specs" / "navigation_time.yaml"], plan, str(nav), seed=1)
    res_all = collect(ALL_SPECS, plan, str(allp), seed=1)  # its summary counts experiences per automaton
    run(plan, str(rec), seed=1, record_all=True, trace=False)
    b0 = _db_bytes(base)
    out = {"base_bytes": b0, "navigation_time": _db_bytes(nav) - b0, "all_specs": _db_bytes(allp) - b0,
           "record_all": _db_bytes(rec) - b0}
    recorded = {a.split("/")[0] for a, c in res_all.counts().items() if c["activations"]}
    out["problems_recorded"] = len(recorded)
    per: dict[str, int] = {}
    for spec in ALL_SPECS:  # each spec alone, on its own store: the bytes of each problem
        db = tmp / f"one-{Path(spec).stem}.db"
        res = collect([spec], plan, str(db), seed=1)
        if any(c["activations"] for c in res.counts().values()):
            per[Path(spec).stem] = _db_bytes(db) - b0
    out["per_spec"] = per
    out["ratio"] = out["record_all"] / max(out["navigation_time"], 1)
    return out


def figure7_wall(seed: int = 1) -> float:
    """Wall seconds of the whole 30-iteration protocol for one seed with ``--jobs 2``."""
    out = Path(tempfile.mkdtemp(prefix="roll-f7-"))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "roll_cli.cli.app", "experiment", "figure7", "--seeds", str(seed),
                    "--jobs", "2", "--out", str(out), "--json"], cwd=REPO, check=True, capture_output=True)
    return time.perf_counter() - t0


def main(figure7: bool = True) -> None:
    """Print every pipeline figure."""
    os.chdir(REPO)
    s = cli_start()
    print("## CLI start")
    for k, v in s.items():
        print(f"  {k:16s} {v.fmt('ms', 1000, 1)}")
    print(f"  floor: roll --help < 300 ms -> {'met' if s['roll --help'].median < 0.3 else 'MISSED'}")
    c = collection_overhead()
    print(f"## Collection overhead (set-the-table, {c['specs']} shipped specs against none)")
    print(f"  all specs {c['all specs'].fmt()}\n  no specs  {c['no specs'].fmt()}")
    print(f"  ratio     {c['ratio'].fmt('x')}  floor <= 1.05 -> {'met' if c['ratio'].median <= 1.05 else 'MISSED'}")
    b = storage_vs_record_all()
    print("## Storage of one set-the-table run (record payload bytes added to a SQLite store)")
    print(f"  record-all (every fluent every tick): {b['record_all']:>10,d}")
    print(f"  navigation-time spec:                 {b['navigation_time']:>10,d}")
    print(f"  ratio record-all / navigation-time:   {b['ratio']:>10.1f} x")
    print(f"  all shipped specs: {b['all_specs']:,d} bytes for {b['problems_recorded']} recorded learning problems"
          f" = {b['all_specs'] / max(b['problems_recorded'], 1):,.0f} bytes per problem")
    for name, n in sorted(b["per_spec"].items()):
        print(f"    {name + ':':<28} {n:>10,d}  (record-all / this: {b['record_all'] / max(n, 1):,.0f} x)")
    if figure7:
        w = figure7_wall()
        print(f"## Figure 7 protocol, one seed, 30 iterations, --jobs 2: {w:.0f} s wall"
              f"  floor < 600 s -> {'met' if w < 600 else 'MISSED'}")


if __name__ == "__main__":
    main(figure7="--no-figure7" not in sys.argv)
