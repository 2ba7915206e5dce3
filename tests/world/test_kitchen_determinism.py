"""Same seed, same run; another seed, another run."""

from __future__ import annotations

from typing import Any

from roll_cli.core.enums import ActionStatus
from roll_cli.world.kitchen import KitchenWorld, load_world
from tests.world._kitchen import SMALL


def _trace(w: KitchenWorld, seed: int) -> list[Any]:
    w.reset(seed)
    out: list[Any] = []
    for prim, args in [("navigate", {"goal": "cupboard"}), ("grip", {"object": "plate-1", "hand": "right"}),
                       ("navigate", {"goal": "table"}), ("perceive", {"type": "plate"})]:
        a = w.start(prim, args)
        while a.status is ActionStatus.RUNNING:
            w.step()
            out.append((w.time, w.fluent("robot"), w.fluent("robot-velocity"), w.fluent("person"),
                        w.fluent("held-right")))
        out.append((prim, a.status, a.result, a.failure_class))
    out.append(sorted(w.fluent("objects").items()))
    return out


def test_same_seed_identical_trace() -> None:
    w = load_world()
    try:
        a = _trace(w, 7)
        b = _trace(w, 7)
        c = _trace(w, 8)
    finally:
        w.close()
    w2 = load_world()
    try:
        d = _trace(w2, 7)  # a fresh world too
    finally:
        w2.close()
    assert a == b == d
    assert a != c


def test_second_layout_runs() -> None:
    w = load_world(SMALL)
    try:
        assert w.name == "kitchen-small"
        tr = _trace(w, 1)
        assert [t for t in tr if isinstance(t[0], str)][:3] == [
            ("navigate", ActionStatus.SUCCEEDED, tr[[i for i, t in enumerate(tr) if t[0] == "navigate"][0]][2], None),
            ("grip", ActionStatus.SUCCEEDED, "plate-1", None),
            ("navigate", ActionStatus.SUCCEEDED, tr[[i for i, t in enumerate(tr) if t[0] == "navigate"][1]][2], None),
        ]
    finally:
        w.close()


def test_fluents_are_all_there_and_typed() -> None:
    from roll_cli.core.geometry import Pose

    w = load_world()
    try:
        names = {"robot", "robot-velocity", "timestep", "held-left", "held-right", "carrying", "load-mass",
                 "person-in-kitchen", "floor-wetness", "objects", "person"}
        assert names <= w.fluent_names()
        assert isinstance(w.fluent("robot"), Pose) and isinstance(w.fluent("person"), Pose)
        assert w.fluent("timestep") == w.time == 0.0
        w.step()
        assert w.fluent("timestep") == w.time == w.dt
        assert isinstance(w.fluent("objects")["pot"], Pose)
        assert w.fluent("carrying") is False and w.fluent("load-mass") == 0.0
    finally:
        w.close()
