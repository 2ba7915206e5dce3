"""The household plans run through the plan interpreter in the pybullet kitchen."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from roll_cli.core.enums import RunStatus, TaskStatus
from roll_cli.plan import Interpreter, load_library
from roll_cli.world.kitchen import KitchenWorld, load_world
from tests.world._kitchen import REPO, SMALL

PLANS = REPO / "plans"


@pytest.fixture(scope="module")
def world() -> Iterator[KitchenWorld]:
    w = load_world()
    yield w
    w.close()


def _run(w: KitchenWorld, file: str, plan: str, args: dict | None = None, seed: int = 0):  # type: ignore[no-untyped-def]
    lib = load_library(PLANS / file, primitives=w.primitives(), functions=w.functions())
    return Interpreter(lib, w, functions=w.functions()).run(plan, args or {}, seed=seed)


def _navs(summary) -> list:  # type: ignore[no-untyped-def]
    return [t for t in summary.tasks if t.name == "navigate"]


def test_set_the_table(world: KitchenWorld) -> None:
    s = _run(world, "set_table.yaml", "set-the-table", seed=3)
    assert s.status is RunStatus.SUCCEEDED, s.failure_message
    navs = _navs(s)
    assert 6 <= len(navs) <= 9
    assert all(t.status is TaskStatus.SUCCEEDED for t in navs)
    table = world.layout.furniture_named("table")
    for name in ("plate-1", "plate-2", "cup-1", "cup-2", "fork-1", "knife-1"):
        p = world.fluent("objects")[name]
        assert table.contains_xy(p.x, p.y) and p.z > table.top, name
    # durations vary between navigation tasks, for physical reasons
    d = [t.t_end - t.t_begin for t in navs]
    assert max(d) > 1.5 * min(d)


def test_cook_pasta_has_many_short_navigations(world: KitchenWorld) -> None:
    s = _run(world, "cook_pasta.yaml", "cook-pasta", seed=1)
    assert s.status is RunStatus.SUCCEEDED, s.failure_message
    navs = _navs(s)
    assert len(navs) >= 9
    grips = [t for t in s.tasks if t.name == "grip" and t.args.get("object") == "pot"]
    assert grips and all(t.args["hand"] == "both" for t in grips)
    p = world.fluent("objects")["pot"]
    assert world.layout.furniture_named("stove").contains_xy(p.x, p.y)


def test_clean_floor_wets_zones(world: KitchenWorld) -> None:
    s = _run(world, "clean_floor.yaml", "clean-floor", seed=2)
    assert s.status is RunStatus.SUCCEEDED, s.failure_message
    wipes = [t for t in s.tasks if t.name == "wipe"]
    assert len(wipes) == len(world.layout.zones)
    assert max(world.functions()["zone_wetness"].fn(z.name) for z in world.layout.zones) > 0.0


@pytest.mark.parametrize("args", [{"n": 4}, {"n": 3, "mode": "grid", "step": 1.5},
                                  {"n": 2, "mode": "list", "poses": [[4.0, 1.0], [4.0, 3.0, 1.57]]},
                                  {"n": 3, "x_range": [3.5, 5.0], "y_range": [0.5, 3.5]}])
def test_random_navigation_modes(world: KitchenWorld, args: dict) -> None:
    s = _run(world, "random_navigation.yaml", "random-navigation", args, seed=4)
    assert s.status is RunStatus.SUCCEEDED, s.failure_message
    assert len(_navs(s)) == args["n"]
    assert s.result == args["n"]


def test_set_the_table_in_the_second_layout(tmp_path: Path) -> None:
    w = load_world(SMALL)
    try:
        s = _run(w, "set_table.yaml", "set-the-table", seed=0)
        assert s.status is RunStatus.SUCCEEDED, s.failure_message
        assert len(_navs(s)) >= 6
    finally:
        w.close()
