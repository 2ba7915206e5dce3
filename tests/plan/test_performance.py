"""Large plans behave: a 1,000-tick idle plan and a 20,000-task loop run to the right
counts, with and without an on_tick listener. Their speed is measured in
``benchmarks/interpreter_bench.py`` (``make bench``), not here."""

from __future__ import annotations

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


def test_idle_plan_and_many_tasks(tmp_path: Path) -> None:
    world = ToyWorld()
    lib = load(write(tmp_path, BENCH), world)
    interp = Interpreter(lib, world)
    summary = interp.run("idle")
    assert summary.status is RunStatus.SUCCEEDED and summary.ticks == 1000
    n = 20_000
    summary = interp.run("tasks", {"n": n})
    assert len(summary.tasks) == n + 2 and summary.ticks == 0

    class OnTick(PlanListener):
        def __init__(self) -> None:
            self.ticks = 0

        def on_tick(self, event: object) -> None:
            self.ticks += 1

    counter = OnTick()
    summary = Interpreter(lib, world, listeners=[counter]).run("idle")
    assert summary.ticks == counter.ticks == 1000
