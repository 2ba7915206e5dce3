"""Property test: random trees of seq/par/pursue over count(n) take the time they must,
and their events nest properly (begin before children, end after them)."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from roll_cli.core.enums import RunStatus
from roll_cli.plan import Interpreter
from roll_cli.world.toy import ToyWorld
from tests.plan.recording import Recorder, load

leaf = st.integers(min_value=0, max_value=4).map(lambda n: ("count", n))
trees = st.recursive(
    leaf,
    lambda kids: st.tuples(st.sampled_from(["seq", "par", "pursue"]), st.lists(kids, min_size=1, max_size=3)),
    max_leaves=8,
)


def ticks_of(tree: Any) -> int:
    kind, body = tree
    if kind == "count":
        return body
    parts = [ticks_of(c) for c in body]
    return {"seq": sum, "par": max, "pursue": min}[kind](parts)


def to_yaml(tree: Any, indent: int) -> str:
    pad = " " * indent
    kind, body = tree
    if kind == "count":
        return f"{pad}- count: {{n: {body}}}\n"
    return f"{pad}- {kind}:\n" + "".join(to_yaml(c, indent + 4) for c in body)


@settings(max_examples=60, deadline=None)
@given(trees)
def test_durations_and_nesting(tree: Any) -> None:
    text = "plans:\n  main:\n    body:\n" + to_yaml(tree, 6)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "p.yaml"
        path.write_text(text)
        world = ToyWorld()
        rec = Recorder(ticks=False)
        summary = Interpreter(load(path, world), world, listeners=[rec]).run("main")
    assert summary.status is RunStatus.SUCCEEDED
    assert summary.ticks == ticks_of(tree)
    # proper nesting: a task begins inside its open parent and ends after all its children
    assert len(rec.began) == len(rec.ended) == len(summary.tasks)
    parent_of = {r.id: r.parent_id for r in summary.tasks}
    open_ids: set[int] = set()
    begins, ends = iter(rec.began), iter(rec.ended)
    for ev in rec.events:
        if ev[0] == "begin":
            b = next(begins)
            assert b.task.parent_id is None or b.task.parent_id in open_ids
            open_ids.add(b.task.id)
        elif ev[0] == "end":
            e = next(ends)
            assert e.task.id in open_ids
            assert not any(parent_of[i] == e.task.id for i in open_ids)
            open_ids.remove(e.task.id)
    assert not open_ids
    times = [ev[2] if ev[0] == "begin" else ev[3] for ev in rec.events if ev[0] in ("begin", "end")]
    assert times == sorted(times)
