"""``roll report`` of a store with 100 runs and 10,000 activations: written in under 10 s.

``python -m benchmarks.report_bench [--quick]`` (or ``make bench``) builds the store as
``scaling_bench`` does: one real collect of ``random-navigation`` in the kitchen with the
``navigation_time`` spec (99 navigations, so 99 ``navigation`` activations and one
``robot-path`` activation with its pose trace: 100 activations a run), recorded, then
replayed through ``begin_run``/``finish_run`` with new seeds into a fresh SQLite store of
100 runs (``--quick``: 20 runs, 2,000 activations).

It then measures what a user runs: ``roll report --store STORE --out DIR`` as a fresh
subprocess each time (``python -m roll_cli``: the interpreter's start, every import, the
whole report: overview, run list, 100 run pages with their timelines, task trees and path
charts on the world's map, the automata page with its CSV exports, and whatever other pages
exist), into a fresh directory, :data:`REPS` times. It prints the best and the median wall
seconds and the CPU seconds of the child (user + system, from ``getrusage``; a loaded
machine inflates them less than wall time), the floor (10 s) and the ratio of the median
wall time to it. The first run counts like the others: nothing is warmed up in advance.
``python -m benchmarks.report_bench`` exits 1 when the median is over the floor.
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks import scaling_bench

RUNS = 100
NAVS = 99  # navigations a run: 99 navigation activations + 1 robot-path = 100 activations
FLOOR = 10.0
REPS = 3


@dataclass(frozen=True, slots=True)
class ReportTimes:
    """Wall and CPU seconds of each ``roll report`` subprocess."""

    wall: tuple[float, ...]
    cpu: tuple[float, ...]

    @property
    def median(self) -> float:
        """The median wall seconds (what the floor is checked against)."""
        return statistics.median(self.wall)

    @property
    def ok(self) -> bool:
        """The median wall time is under the floor."""
        return self.median < FLOOR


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


def roll_report(url: str, out: Path) -> tuple[float, float]:
    """Run ``roll report --store url --out out`` as a fresh process; its wall and CPU seconds.

    Raises:
        RuntimeError: it did not exit 0 (with its stderr).
    """
    cmd = [sys.executable, "-m", "roll_cli", "report", "--store", url, "--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env={**os.environ, "COLUMNS": "200"})
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"roll report exited {proc.returncode}: {proc.stderr.strip()[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main(argv: list[str] | None = None) -> ReportTimes:
    """Build the store, run ``roll report`` ``REPS`` times as a subprocess; print and
    return the times."""
    args = sys.argv[1:] if argv is None else argv
    runs = 20 if "--quick" in args else RUNS
    with tempfile.TemporaryDirectory(prefix="roll-report-bench-") as d:
        url = str(Path(d) / "store.db")
        t0 = time.perf_counter()
        acts = build(url, runs)
        built = time.perf_counter() - t0
        wall: list[float] = []
        cpu: list[float] = []
        for i in range(REPS):
            w, c = roll_report(url, Path(d) / f"report{i}")
            wall.append(w)
            cpu.append(c)
        files = sum(1 for p in (Path(d) / "report0").rglob("*") if p.is_file())
    times = ReportTimes(tuple(wall), tuple(cpu))
    med = times.median
    print(f"roll report of {runs} runs, {acts:,} activations ({files} files; store built in {built:.1f} s), "
          f"a fresh process each time, {REPS} times:\n"
          f"  wall: best {min(wall):.2f} s, median {med:.2f} s (max {max(wall):.2f} s)\n"
          f"  CPU:  best {min(cpu):.2f} s, median {statistics.median(cpu):.2f} s\n"
          f"  floor < {FLOOR:.0f} s; median / floor = {med / FLOOR:.2f}: {'ok' if times.ok else 'OVER'}", flush=True)
    return times


if __name__ == "__main__":
    sys.exit(0 if main().ok else 1)
