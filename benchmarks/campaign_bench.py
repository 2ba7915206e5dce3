"""Campaign figures (docs/scale.md): ``random_navigation`` collects with 1 and 2 workers
on each executor (runs/s, speed-up), Ray's start and per-task overhead against the local
pool, and PostgreSQL ingest with 1, 2, 4 and 8 concurrent writers (runs/s, values/s:
the measured ceiling of one store server).

``python -m benchmarks.campaign_bench [--quick] [--no-ray] [--ingest-only]``.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from benchmarks.common import stat
from benchmarks.store_bench import PG_DEFAULT, SPEC_HASH, make_run

ROOT = Path(__file__).resolve().parents[1]
#: A run of the ingest: 20 root activations of 8 values (160 values), as a navigation-heavy collect.
INGEST_EXP, INGEST_VALUES = 20, 8


def _writer(url: str, n_runs: int, start: Any) -> float:
    """One ingest writer: ``n_runs`` runs, one transaction each, after ``start`` is set."""
    from roll_cli.store import open_store

    summary, exps = make_run(INGEST_EXP, INGEST_VALUES)
    with open_store(url) as s:
        sid = s.register_spec("experience", "bench", SPEC_HASH, "automata: {}\n")
        start.wait()
        t0 = time.perf_counter()
        for _ in range(n_runs):
            rid = s.begin_run(summary.info, datetime.now(UTC))
            s.finish_run(rid, summary, exps, {SPEC_HASH: sid})
        return time.perf_counter() - t0


def ingest(base: str, writers: int, runs_each: int) -> tuple[float, float]:
    """(runs/s, values/s) of ``writers`` concurrent processes into one fresh PG schema."""
    import sqlalchemy as sa

    from roll_cli.store import open_store

    schema = f"roll_bench_c{uuid.uuid4().hex[:8]}"
    eng = sa.create_engine(base)
    with eng.begin() as c:
        c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    url = f"{base}?options=-csearch_path%3D{schema}"
    try:
        open_store(url).close()
        ctx = multiprocessing.get_context("spawn")
        with ctx.Manager() as m:
            start = m.Event()
            with ctx.Pool(writers) as pool:
                res = [pool.apply_async(_writer, (url, runs_each, start)) for _ in range(writers)]
                time.sleep(1.0 + 0.3 * writers)  # every writer connected and waiting
                t0 = time.perf_counter()
                start.set()
                for r in res:
                    r.get(600)
                wall = time.perf_counter() - t0
        n = writers * runs_each
        return n / wall, n * INGEST_EXP * INGEST_VALUES / wall
    finally:
        with eng.begin() as c:
            c.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        eng.dispose()


@dataclass(frozen=True)
class Rate:
    """Runs/s of one campaign: over the whole execution, and once every worker has made
    its first run (a fresh worker's first run pays its imports and world load)."""

    whole: float
    warm: float


def collect_rate(executor: str, jobs: int, runs: int, store: str) -> Rate:
    """Runs/s of a ``random_navigation`` campaign (``n: 3``, no trace): from the first
    run to the last commit (the driver's checks before the first run excluded; the
    pool's start and each worker's first run included), and from the ``jobs``-th commit
    to the last (``runs - jobs`` runs: each worker's first run excluded)."""
    from roll_cli.stages.campaign import CampaignParams, run_campaign
    from roll_cli.store import open_store

    params = CampaignParams(specs=(str(ROOT / "specs" / "navigation_time.yaml"),),
                            plan_file=str(ROOT / "plans" / "random_navigation.yaml"), plan_name=None, world=None,
                            args={"n": 3}, seed=0, runs=runs, trace=False)
    t: dict[str, float] = {}
    out = run_campaign(params, store, jobs=jobs, executor=executor,
                       on_start=lambda _c, _n: t.setdefault("t0", time.perf_counter()))
    wall = time.perf_counter() - t["t0"]
    assert out.campaign.done == runs, out.campaign
    with open_store(store, readonly=True) as s:
        ends = sorted(r.wall_end for r in s.runs() if r.wall_end is not None)
    warm = (ends[-1] - ends[jobs - 1]).total_seconds()
    return Rate(runs / wall, (runs - jobs) / warm if warm > 0 else float("nan"))


def _noop(i: int) -> int:
    return i


def overheads(ray_tmp: str) -> dict[str, float]:
    """Seconds: Ray's local start and shutdown, a pool's start; per trivial task on each."""
    from concurrent.futures import ProcessPoolExecutor

    import ray

    out: dict[str, float] = {}
    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, _temp_dir=ray_tmp, logging_level="ERROR", log_to_driver=False)
    task = ray.remote(_noop)
    ray.get(task.remote(0))
    out["ray start (to first task done)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ray.get([task.remote(i) for i in range(200)])
    out["ray per task"] = (time.perf_counter() - t0) / 200
    t0 = time.perf_counter()
    ray.shutdown()
    out["ray shutdown"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        pool.submit(_noop, 0).result()
        out["pool start (to first task done)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        list(pool.map(_noop, range(200)))
        out["pool per task"] = (time.perf_counter() - t0) / 200
    return out


def main(argv: list[str] | None = None) -> None:
    """Print the campaign figures."""
    args = sys.argv[1:] if argv is None else argv
    quick = "--quick" in args
    base = os.environ.get("ROLL_BENCH_PG", PG_DEFAULT)
    try:
        import ray  # noqa: F401

        has_ray = "--no-ray" not in args
    except ImportError:
        has_ray = False
        print("ray: not installed, its figures skipped (pip install 'roll-cli[ray]')")
    print("\n## Campaigns (docs/scale.md)", flush=True)
    print(f"cores: {os.cpu_count()}; load average before: {os.getloadavg()[0]:.2f}")
    print("\n### PostgreSQL ingest (runs of 20 activations, 160 values; one transaction per run)")
    runs_each = 30 if quick else 100
    print("| writers | runs/s | values/s |\n|---|---|---|")
    try:
        for w in (1, 2, 4, 8):
            r, v = ingest(base, w, runs_each)
            print(f"| {w} | {r:.0f} | {v:,.0f} |", flush=True)
    except Exception as exc:
        print(f"postgresql: skipped ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})")
    if "--ingest-only" in args:
        return
    # Enough runs that a worker's start (the pool's forkserver, imports, world load: 1-2.5 s
    # a worker) is a small share of its part: with 12 runs (6 a worker, under 2 s of work)
    # the start alone held 2 workers to about 1 worker's speed on any machine.
    runs = 12 if quick else 80
    tmp = tempfile.mkdtemp(prefix="rb", dir="/tmp")
    try:
        print(f"\n### random_navigation campaigns ({runs} runs of n=3, SQLite, runs/s from the first run; "
              "warm: once each worker made its first run)")
        print("| executor | 1 worker | 2 workers | speed-up | warm 1 | warm 2 | warm speed-up |\n"
              "|---|---|---|---|---|---|---|")
        speedups: dict[str, tuple[float, float]] = {}
        for ex in ("local", *(("ray",) if has_ray else ())):
            if ex == "ray":  # one cluster for both rows: its start is measured below
                import ray

                ray.init(num_cpus=2, include_dashboard=False, _temp_dir=str(Path(tmp) / "ray"),
                         logging_level="ERROR", log_to_driver=False)
            one: list[Rate] = []
            two: list[Rate] = []
            for k in range(2):  # interleaved, so the machine's noise hits both alike
                one.append(collect_rate(ex, 1, runs, str(Path(tmp) / f"{ex}1-{k}.db")))
                two.append(collect_rate(ex, 2, runs, str(Path(tmp) / f"{ex}2-{k}.db")))
            r1, r2 = stat([r.whole for r in one]).median, stat([r.whole for r in two]).median
            w1, w2 = stat([r.warm for r in one]).median, stat([r.warm for r in two]).median
            speedups[ex] = (r2 / r1, w2 / w1)
            print(f"| {ex} | {r1:.2f} | {r2:.2f} | {r2 / r1:.2f} | {w1:.2f} | {w2:.2f} | {w2 / w1:.2f} |", flush=True)
            if ex == "ray":
                ray.shutdown()
        print("\nspeed-up with 2 workers (floor 1.6 on 2 idle cores): "
              + "; ".join(f"{ex} {a:.2f} (warm {b:.2f})" for ex, (a, b) in speedups.items()))
        if has_ray:
            print("\n### Executor overhead (s)")
            for k, v in overheads(str(Path(tmp) / "ray")).items():
                print(f"- {k}: {v:.4f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
