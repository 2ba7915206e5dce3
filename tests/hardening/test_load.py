"""Pathological but valid load: many automata, fast interval sampling, a huge plan, a
store of a million data values, and memory that does not grow with the number of runs.
Measured figures are printed (run with ``-s``) and recorded in docs/reliability.md."""

from __future__ import annotations

import gc
import resource
import time
import tracemalloc
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import pytest

from roll_cli.automata import AutomataListener
from roll_cli.automata.spec import load_experience_spec
from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary
from roll_cli.plan import Interpreter
from roll_cli.plan.parser import load_library
from roll_cli.store import open_store
from roll_cli.world.toy import ToyWorld
from tests.hardening.helpers import PLAN, invoke


def _max_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@contextmanager
def measured(label: str, limit_s: float, *, trace: bool = True) -> Iterator[dict[str, float]]:
    """Time and memory of a block; asserts the time limit and prints both. With ``trace``
    the memory is tracemalloc's peak; without (big blocks, where tracemalloc would slow
    them down several times) it is the growth of the process's maximum RSS."""
    gc.collect()
    rss0 = _max_rss_mb()
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    fig: dict[str, float] = {}
    try:
        yield fig
    finally:
        fig["seconds"] = time.perf_counter() - t0
        if trace:
            fig["peak_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
            tracemalloc.stop()
        else:
            fig["max_rss_growth_mb"] = _max_rss_mb() - rss0
        print(f"\n[load] {label}: " + ", ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}"
                                               for k, v in fig.items()))
    assert fig["seconds"] < limit_s, fig


def _library(tmp_path: Path, text: str, world: ToyWorld):  # type: ignore[no-untyped-def]
    plan = tmp_path / "plan.yaml"
    plan.write_text(text)
    return load_library(plan, primitives=world.primitives(), functions=tuple(world.functions()))


def _spec(tmp_path: Path, text: str, library, world: ToyWorld):  # type: ignore[no-untyped-def]
    f = tmp_path / "spec.yaml"
    f.write_text(text)
    return load_experience_spec(f, plans=library, primitives=world.primitives(),
                                fluent_names=world.fluent_names(), functions=world.functions())


@pytest.mark.timeout(120)
def test_thousand_automata_on_one_run(tmp_path: Path) -> None:
    world = ToyWorld()
    lib = _library(tmp_path, PLAN, world)
    kinds = ["{plan-execution: navigate}", "{plan-execution: tour}", "{task-path: 'tour/**/navigate'}",
             "{fluent: carrying}"]
    parts = ["automata:"]
    for i in range(1000):
        parts.append(f"  - automaton: a{i}\n    invariant: {kinds[i % 4]}\n"
                     f"    begin: {{t: fluent(\"time\"), r: pose(fluent(\"robot\"))}}\n"
                     f"    end: {{t: fluent(\"time\")}}")
    spec = _spec(tmp_path, "\n".join(parts) + "\n", lib, world)
    listener = AutomataListener([spec], functions=world.functions(), fluents=world)
    with measured("1,000 automata, tour n=3", 120) as fig:
        summary = Interpreter(lib, world, listeners=[listener]).run("tour", {"n": 3}, seed=0)
        exps = listener.experiences()
        fig["experiences"] = len(exps)
    assert summary.status is RunStatus.SUCCEEDED
    assert not listener.errors
    # 250 navigate + 250 path automata x 6 navigations, 250 on the tour (the fluent never holds)
    assert len(exps) == 250 * 6 + 250 * 6 + 250


@pytest.mark.timeout(120)
def test_interval_sampling_at_100_hz(tmp_path: Path) -> None:
    world = ToyWorld(dt=0.01)
    lib = _library(tmp_path, PLAN, world)
    spec = _spec(tmp_path, "automata:\n  - automaton: drive\n    invariant: {plan-execution: tour}\n"
                 "    interval: {rate: 100, data: {r: pose(fluent('robot')), v: fluent('robot-velocity')}}\n",
                 lib, world)
    listener = AutomataListener([spec], functions=world.functions(), fluents=world)
    with measured("interval 100 Hz, tour n=20", 120) as fig:
        summary = Interpreter(lib, world, listeners=[listener]).run("tour", {"n": 20}, seed=0)
        (exp,) = listener.experiences()
        fig["samples"] = sum(1 for d in exp.data if d.name == "v")
        fig["sim_s"] = round(summary.sim_time, 2)
    assert summary.status is RunStatus.SUCCEEDED
    assert abs(fig["samples"] - summary.sim_time * 100) <= 2


@pytest.mark.timeout(120)
def test_plan_with_ten_thousand_tasks(tmp_path: Path) -> None:
    world = ToyWorld()
    lib = _library(tmp_path, "plans:\n  big:\n    body:\n      - let: {i: 0}\n      - loop:\n"
                   "          times: 5000\n          body:\n            - beep: {}\n            - set: {i: 'i + 1'}\n"
                   "      - return: i\n", world)
    spec = _spec(tmp_path, "automata:\n  - automaton: beeps\n    invariant: {plan-execution: beep}\n"
                 "    begin: {t: fluent('time')}\n", lib, world)
    listener = AutomataListener([spec], functions=world.functions(), fluents=world)
    db = tmp_path / "roll.db"
    with measured("plan of 10,000 tasks, run + store", 120) as fig, open_store(str(db)) as store:
        sid = store.register_spec("experience", spec.name, spec.content_hash, spec.text)
        run_id = store.begin_run(RunInfo("big", None, "toy", 0), datetime.now(UTC))
        summary = Interpreter(lib, world, listeners=[listener]).run("big", {}, seed=0)
        store.finish_run(run_id, summary, listener.experiences(), {spec.content_hash: sid}, datetime.now(UTC))
        fig["tasks"] = len(store.tasks(run_id))
    assert summary.status is RunStatus.SUCCEEDED and summary.result == 5000
    assert fig["tasks"] == len(summary.tasks) >= 10_000


@pytest.mark.timeout(180)
def test_store_of_a_million_data_values(tmp_path: Path) -> None:
    db = tmp_path / "roll.db"
    n_runs, n_exp, n_vals = 20, 1000, 50  # 20 x 1,000 x 50 = 1,000,000
    with measured("1,000,000 data values: finish_run x 20", 120, trace=False) as fig, open_store(str(db)) as store:
        sid = store.register_spec("experience", "big", "h" * 64, "automata: []")
        for r in range(n_runs):
            run_id = store.begin_run(RunInfo("p", None, "toy", r), datetime.now(UTC))
            exps = [Experience(key=k + 1, automaton="big", spec_hash="h" * 64, parent_key=None, occurrence=k,
                               task_id=None, t_begin=float(k), t_end=k + 1.0, outcome=TaskStatus.SUCCEEDED,
                               data=tuple(Datum(f"v{j}", DataEvent.BEGIN if j % 2 else DataEvent.END, float(k),
                                                k * 0.5 + j) for j in range(n_vals)))
                    for k in range(n_exp)]
            summary = RunSummary(info=RunInfo("p", None, "toy", r), status=RunStatus.SUCCEEDED, sim_time=1.0,
                                 ticks=10, tasks=())
            store.finish_run(run_id, summary, exps, {"h" * 64: sid}, datetime.now(UTC))
            del exps
        fig["data_values"] = store.stats().data_values
    assert fig["data_values"] == 1_000_000
    with measured("flatten 20,000 activations x 50 columns", 120, trace=False) as fig, open_store(str(db)) as store:
        columns, rows = store.flatten("big")
        fig["rows"] = len(rows)
        assert len(columns) == 12 + n_vals and len(rows) == n_runs * n_exp
        assert rows[-1][columns.index("v3@begin")] == (n_exp - 1) * 0.5 + 3
    out = tmp_path / "big.csv"
    with measured("roll store export (CSV)", 120, trace=False) as fig:
        res = invoke(["store", "export", "--automaton", "big", "--store", str(db), "--out", str(out)])
        assert res.exit_code == 0, res.output
        fig["lines"] = sum(1 for _ in out.open())
    assert fig["lines"] == n_runs * n_exp + 1


@pytest.mark.timeout(120)
def test_memory_does_not_grow_with_runs(tmp_path: Path) -> None:
    """40 runs through one interpreter and one listener (reset per run): the memory held
    after run 40 is within 150 kB of that after run 10 (one run's experiences alone are
    about 10 kB, so keeping them would add 300 kB). A 300-run probe plateaued at 44 kB
    after run 100 (warm-up of caches, not growth)."""
    world = ToyWorld()
    lib = _library(tmp_path, PLAN, world)
    spec = _spec(tmp_path, "automata:\n  - automaton: nav\n    invariant: {plan-execution: navigate}\n"
                 "    begin: {r: pose(fluent('robot'))}\n"
                 "    interval: {rate: 10, data: {v: fluent('robot-velocity')}}\n    end: {s: status()}\n",
                 lib, world)
    listener = AutomataListener([spec], functions=world.functions(), fluents=world)
    interp = Interpreter(lib, world, listeners=[listener])
    held: list[int] = []
    peaks: list[int] = []
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        for seed in range(40):
            tracemalloc.reset_peak()
            interp.run("tour", {"n": 5}, seed=seed)
            assert len(listener.experiences()) == 10
            listener.reset()
            gc.collect()
            cur, peak = tracemalloc.get_traced_memory()
            held.append(cur)
            peaks.append(peak)
    finally:
        tracemalloc.stop()
    elapsed = time.perf_counter() - t0
    print(f"\n[load] 40 runs: {elapsed:.2f} s; held after run 10: {held[9] / 1e3:.0f} kB, after run 60: "
          f"{held[-1] / 1e3:.0f} kB; peak per run {max(peaks) / 1e3:.0f} kB")
    assert held[-1] - held[9] < 150_000, held
    assert max(peaks[20:]) < max(peaks[:20]) * 1.2 + 100_000
