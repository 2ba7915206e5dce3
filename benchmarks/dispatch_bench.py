"""Dispatch cost of the experience automata: task begin+end that match no automaton,
and (for comparison) a task that one automaton matches and records.

The floor (docs/automata.md): with 100 automata attached, a task that matches none of
them costs at most 2 µs per begin+end. Automata are indexed by plan name and label, so
the cost must not grow with their number. Run: ``.venv/bin/python -m benchmarks.dispatch_bench``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from types import MappingProxyType

from roll_cli.automata import AutomataListener, load_experience_text
from roll_cli.core.enums import TaskKind, TaskStatus
from roll_cli.core.records import TaskBegan, TaskEnded, TaskInfo, Tick

REPS = 100_000
ROUNDS = 5


class _Fluents:
    def fluent(self, name: str) -> float:
        return 0.0

    def fluent_names(self) -> frozenset[str]:
        return frozenset({"x"})


def spec_text(n: int) -> str:
    """``n`` automata: plan-execution anchors on p0, p1, ... (every fourth one a label
    anchor), each with begin and end data and a child."""
    out = ["automata:"]
    for i in range(n):
        inv = f"{{task-label: l{i}}}" if i % 4 == 3 else f"{{plan-execution: p{i}}}"
        out += [f"  - automaton: a{i}", f"    invariant: {inv}",
                '    begin: {t: fluent("x")}', "    end: {s: status()}",
                "    children:", f"      - automaton: c{i}", "        invariant: {plan-execution: grip}"]
    return "\n".join(out) + "\n"


def _best(fn: Callable[[], None]) -> float:
    """Best-of-ROUNDS seconds for REPS calls of ``fn``'s loop body (fn runs the loop)."""
    best = float("inf")
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / REPS


def _setup(n: int, name: str, kind: TaskKind) -> tuple[AutomataListener, TaskBegan, TaskEnded]:
    """A listener with ``n`` automata and the begin/end events of one task ``name``."""
    spec = load_experience_text(spec_text(n), f"bench{n}.yaml")
    lst = AutomataListener([spec], fluents=_Fluents())
    task = TaskInfo(id=7, parent_id=3, path=f"/root/seq/{name}", kind=kind, name=name,
                    args=MappingProxyType({"goal": 1}))
    began = TaskBegan(task=task, time=1.0, scope=MappingProxyType({}))
    ended = TaskEnded(task=task, time=2.0, status=TaskStatus.SUCCEEDED)
    return lst, began, ended


def measure(n: int) -> tuple[float, float]:
    """(ns per begin+end of a non-matching task, ns per tick with nothing active)."""
    lst, began, ended = _setup(n, "navigate", TaskKind.PRIMITIVE)
    tick = Tick(index=1, time=1.0, fluents=_Fluents())
    on_begin, on_end, on_tick = lst.on_task_begin, lst.on_task_end, lst.on_tick

    def events() -> None:
        for _ in range(REPS):
            on_begin(began)
            on_end(ended)

    def ticks() -> None:
        for _ in range(REPS):
            on_tick(tick)

    per_pair = _best(events)
    per_tick = _best(ticks)
    assert lst.experiences() == []
    return per_pair * 1e9, per_tick * 1e9


#: Calls per round for a matching task (each one records an activation with its data).
MATCH_REPS = 20_000


def measure_matching(n: int) -> float:
    """ns per begin+end of a task that one of ``n`` automata matches: the activation is
    opened, one begin datum (a fluent) and one end datum (the status) are recorded."""
    lst, began, ended = _setup(n, "p0", TaskKind.PLAN)
    on_begin, on_end = lst.on_task_begin, lst.on_task_end
    best = float("inf")
    for _ in range(ROUNDS):
        lst.reset()
        t0 = time.perf_counter()
        for _ in range(MATCH_REPS):
            on_begin(began)
            on_end(ended)
        best = min(best, time.perf_counter() - t0)
    exps = lst.experiences()
    assert len(exps) == MATCH_REPS and exps[0].automaton == "a0" and len(exps[0].data) == 2
    return best / MATCH_REPS * 1e9


def bare() -> float:
    """ns per two calls of an empty Python function (the cost of dispatch itself)."""

    def f(_ev: object) -> None:
        return None

    ev = object()

    def loop() -> None:
        for _ in range(REPS):
            f(ev)
            f(ev)

    return _best(loop) * 1e9


def main() -> None:
    """Print the cost per begin+end pair and per tick with 1, 10 and 100 automata."""
    base = bare()
    print(f"bare function call x2          : {base:7.0f} ns")
    for n in (1, 10, 100):
        pair, tick = measure(n)
        print(f"{n:3d} automata: begin+end (no match): {pair:7.0f} ns  ({pair / base:4.1f}x bare) | "
              f"tick (nothing active): {tick:5.0f} ns")
    for n in (1, 100):
        m = measure_matching(n)
        print(f"{n:3d} automata: begin+end of a task one of them matches (2 data recorded): {m:7.0f} ns")
    pair100, _ = measure(100)
    verdict = "OK" if pair100 <= 2000 else "TOO SLOW"
    print(f"floor: <= 2000 ns per begin+end with 100 automata: {pair100:.0f} ns {verdict}")


if __name__ == "__main__":
    main()
