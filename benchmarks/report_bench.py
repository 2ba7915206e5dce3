"""``roll report`` of a store with 100 runs and 10,000 activations: written in under 10 s.

``python -m benchmarks.report_bench [--quick]`` (or ``make bench``) builds the store as
``scaling_bench`` does: one real collect of ``random-navigation`` in the kitchen with the
``navigation_time`` spec (99 navigations, so 99 ``navigation`` activations and one
``robot-path`` activation with its pose trace: 100 activations a run), recorded, then
replayed through ``begin_run``/``finish_run`` with new seeds into a fresh SQLite store of
100 runs (``--quick``: 20 runs, 2,000 activations). It then writes the whole report
(``roll_cli.stages.report.write_store_report``, in-process: overview, run list, 100 run
pages with their timelines, task trees and path charts, the world's map with the path
for the newest 10 runs, the automata page with its CSV exports, and whatever other pages
exist) into a fresh directory, three times, and prints the median, min and max wall
seconds (and the median CPU seconds of the process, which a loaded machine inflates less)
against the floor (10 s).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import scaling_bench

RUNS = 100
NAVS = 99  # navigations a run: 99 navigation activations + 1 robot-path = 100 activations
FLOOR = 10.0
REPS = 3


def build(url: str, runs: int) -> int:
    """A store of ``runs`` runs of 100 activations each; returns its activation count."""
    from roll_cli.stages.run import collect
    from roll_cli.store import open_store

    rec = scaling_bench.Recorded()
    with tempfile.TemporaryDirectory() as d, scaling_bench._capturing(rec):
        res = collect([scaling_bench.SPEC], scaling_bench.PLAN, str(Path(d) / "base.db"), runs=1, seed=1,
                      args={"n": NAVS})
    if res.succeeded != 1:
        raise RuntimeError("the base collect did not succeed")
    scaling_bench.replay(url, rec, runs, 1000)
    with open_store(url, readonly=True) as st:
        return sum(r.n_experiences for r in st.runs())


def main(argv: list[str] | None = None) -> float:
    """Build the store, write the report ``REPS`` times; print and return the median seconds."""
    from roll_cli.stages.report import write_store_report

    args = sys.argv[1:] if argv is None else argv
    runs = 20 if "--quick" in args else RUNS
    with tempfile.TemporaryDirectory(prefix="roll-report-bench-") as d:
        url = str(Path(d) / "store.db")
        t0 = time.perf_counter()
        acts = build(url, runs)
        built = time.perf_counter() - t0
        secs: list[float] = []
        cpu: list[float] = []
        files = 0
        for i in range(REPS):
            out = Path(d) / f"report{i}"
            t, c = time.perf_counter(), time.process_time()
            res = write_store_report(url, out)
            secs.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            files = len(res.files)
        med = statistics.median(secs)
        ok = "ok" if med < FLOOR else "OVER"
        print(f"report of {runs} runs, {acts:,} activations ({files} files; store built in {built:.1f} s): "
              f"median {med:.2f} s (min {min(secs):.2f}, max {max(secs):.2f}; CPU {statistics.median(cpu):.2f} s) "
              f"over {REPS}; floor < {FLOOR:.0f} s: {ok}", flush=True)
        return med


if __name__ == "__main__":
    main()
