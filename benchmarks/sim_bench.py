"""Simulation benchmark of the pybullet kitchen.

Figures:
* real-time factor (simulated seconds per wall second) of a whole ``set-the-table`` run
  through the plan interpreter, and of bare navigation (world stepped directly);
* the overhead ratio: wall time of the interpreted run divided by the wall time of bare
  ``stepSimulation`` of the same scene for the same number of physics steps (nothing
  else: no controller, no interpreter). Runs are interleaved and repeated; medians with
  min and max are printed.

Run: ``.venv/bin/python -m benchmarks.sim_bench [reps]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.common import ratio_stat, stat

REPO = Path(__file__).resolve().parents[1]


def bench_set_table(world: Any, reps: int) -> dict[str, Any]:
    """Time interpreted set-the-table runs and bare stepping of the same scene, interleaved."""
    import pybullet as pb

    from roll_cli.plan import Interpreter, load_library

    lib = load_library(REPO / "plans" / "set_table.yaml", primitives=world.primitives(), functions=world.functions())
    interp = Interpreter(lib, world, functions=world.functions())
    runs, bares, rtfs = [], [], []
    sim = 0.0
    for rep in range(reps):
        t0 = time.perf_counter()
        s = interp.run("set-the-table", {}, seed=rep)
        wall = time.perf_counter() - t0
        assert s.status == "succeeded", s.failure_message
        steps = s.ticks * world.substeps
        sim = s.sim_time
        world.reset(rep)
        cid = world._cid
        t0 = time.perf_counter()
        for _ in range(steps):
            pb.stepSimulation(physicsClientId=cid)
        bare = time.perf_counter() - t0
        runs.append(wall)
        bares.append(bare)
        rtfs.append(s.sim_time / wall)
    return {"rtf": stat(rtfs), "ratio": ratio_stat(runs, bares), "wall": stat(runs), "bare": stat(bares),
            "sim_time": sim}


def bench_navigation(world: Any, n: int = 30, seed: int = 0) -> dict[str, Any]:
    """RTF of ``n`` random navigation tasks stepped directly (no interpreter)."""
    world.reset(seed)
    rnd = world.functions()["random_free_pose"].fn
    t0 = time.perf_counter()
    ok = 0
    for _ in range(n):
        a = world.start("navigate", {"goal": rnd()})
        while a.status == "running":
            world.step()
        ok += a.status == "succeeded"
    wall = time.perf_counter() - t0
    return {"rtf": world.time / wall, "sim_time": world.time, "wall": wall, "succeeded": ok, "n": n}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmarks, print and return the figures."""
    from roll_cli.world.kitchen import load_world

    args = sys.argv[1:] if argv is None else argv
    reps = int(args[0]) if args else 5
    world = load_world(REPO / "data" / "worlds" / "kitchen.yaml")
    try:
        t0 = time.perf_counter()
        world.reset(0)
        reset_s = time.perf_counter() - t0
        nav = bench_navigation(world)
        st = bench_set_table(world, reps)
    finally:
        world.close()
    print(f"world reset (rebuild scene): {reset_s * 1000:.1f} ms")
    print(f"random navigation x{nav['n']}: {nav['succeeded']} succeeded, {nav['sim_time']:.1f} sim s "
          f"in {nav['wall']:.2f} wall s, RTF {nav['rtf']:.0f}")
    print(f"set-the-table ({st['sim_time']:.1f} sim s): RTF {st['rtf'].fmt('', digits=0)}")
    print(f"  wall {st['wall'].fmt('s')}, bare stepSimulation {st['bare'].fmt('s')}")
    print(f"  overhead ratio (interpreted run / bare stepSimulation): {st['ratio'].fmt('x', digits=2)}")
    return {"navigation": nav, "set_table": st, "reset_s": reset_s}


if __name__ == "__main__":
    main()
