"""Hot-path costs: ticks per second of an idle plan, cost of a task begin+end.

The bounds are loose (a slow CI machine must pass); the measured figures are printed
(``pytest -s``) and recorded in docs/plan-interpreter.md.
"""

from __future__ import annotations

import time
from pathlib import Path

from roll_cli.core.enums import RunStatus
from roll_cli.plan import Interpreter, PlanListener
from roll_cli.world.toy import ToyWorld
from tests.plan.recording import load, write

BENCH = """
    plans:
      idle:
        body:
          - count: {n: 1000}
      tasks:
        params: [n]
        body:
          - loop:
              times: n
              body:
                - call: "1"
    """


def best_of(k: int, fn) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def test_idle_ticks_per_second_and_task_cost(tmp_path: Path) -> None:
    world = ToyWorld()
    lib = load(write(tmp_path, BENCH), world)
    interp = Interpreter(lib, world)
    summary = interp.run("idle")
    assert summary.status is RunStatus.SUCCEEDED and summary.ticks == 1000
    idle = best_of(5, lambda: interp.run("idle"))
    ticks_per_s = 1000 / idle
    n = 20_000
    summary = interp.run("tasks", {"n": n})
    assert len(summary.tasks) == n + 2 and summary.ticks == 0
    per_task = best_of(3, lambda: interp.run("tasks", {"n": n})) / (n + 2)

    class OnTick(PlanListener):
        def on_tick(self, event: object) -> None:
            pass

    with_tick = Interpreter(lib, world, listeners=[OnTick()])
    tick_listener = 1000 / best_of(5, lambda: with_tick.run("idle"))
    print(f"\nidle count(1000): {ticks_per_s:,.0f} ticks/s (0 listeners), {tick_listener:,.0f} ticks/s "
          f"(1 on_tick listener); task begin+end with 0 listeners: {per_task * 1e6:.2f} us")
    assert ticks_per_s > 20_000
    assert per_task < 100e-6
