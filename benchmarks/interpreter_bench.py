"""Interpreter hot path: idle ticks per second and the cost of a task begin+end, in the
toy world (no physics), with no listener and with one ``on_tick`` listener.

Run: ``.venv/bin/python -m benchmarks.interpreter_bench``.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from roll_cli.plan import Interpreter, PlanListener, load_library
from roll_cli.world.toy import ToyWorld

PLANS = """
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


def _best(k: int, fn: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


class _OnTick(PlanListener):
    def on_tick(self, event: object) -> None:
        pass


def main() -> dict[str, float]:
    """Print and return the figures."""
    world = ToyWorld()
    path = Path(tempfile.mkdtemp(prefix="roll-interp-")) / "bench.yaml"
    path.write_text(PLANS)
    lib = load_library(path, primitives=world.primitives(), functions=tuple(world.functions()))
    bare = Interpreter(lib, world, functions=world.functions())
    ticking = Interpreter(lib, world, listeners=[_OnTick()], functions=world.functions())
    n = 20_000
    out = {
        "ticks_per_s": 1000 / _best(5, lambda: bare.run("idle")),
        "ticks_per_s_on_tick": 1000 / _best(5, lambda: ticking.run("idle")),
        "task_us": _best(3, lambda: bare.run("tasks", {"n": n})) / (n + 2) * 1e6,
    }
    print(f"idle count(1000): {out['ticks_per_s']:,.0f} ticks/s (no listener), "
          f"{out['ticks_per_s_on_tick']:,.0f} ticks/s (one on_tick listener); "
          f"task begin+end, no listener: {out['task_us']:.2f} us (best of repetitions)")
    return out


if __name__ == "__main__":
    main()
