"""Figure 7's second layout, ``kitchen_l``: an L-shaped room with the door in the east
wall, registered like the other shipped kitchens; it passes the world conformance kit,
the shipped plans validate against it, and the Figure 7 plans (set-the-table,
cook-pasta, random-navigation) run to success in it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.data import shipped
from roll_cli.world import check_world
from roll_cli.world.builtin import kitchen_l
from roll_cli.world.kitchen import load_layout

runner = CliRunner()
KITCHEN_ARGS: dict[str, dict[str, Any]] = {
    "navigate": {"goal": "table"}, "grip": {"object": "plate-1"}, "perceive": {"type": "plate"},
    "wipe": {"zone": "floor-a"}, "release": {"object": "plate-1", "goal": "table"},
}


def test_it_is_another_room_with_another_door_and_furniture() -> None:
    lay, default = load_layout("kitchen_l"), load_layout("kitchen")
    assert lay.name == "kitchen-l"
    assert lay.room.door.wall == "east" and default.room.door.wall != "east"
    furn = {f.name: f for f in lay.furniture}
    # the north-east corner (x 5..7, y 4..6) is walled off: the free floor is an L
    assert furn["pantry-wall"].contains_xy(6.0, 5.0) and furn["pantry-wall"].contains_xy(5.1, 5.9)
    assert not any(f.contains_xy(6.0, 2.8) for f in lay.furniture)  # in front of the door
    moved = [n for n, f in furn.items() if n in {g.name for g in default.furniture}
             and (f.pose.x, f.pose.y) != next((g.pose.x, g.pose.y) for g in default.furniture if g.name == n)]
    assert {"table", "cupboard", "sink", "counter", "stove"} <= set(moved)


def test_only_the_geometry_differs_from_the_default_kitchen() -> None:
    lay, default = load_layout("kitchen_l"), load_layout("kitchen")
    assert lay.noise == default.noise and lay.robot.max_speed == default.robot.max_speed
    assert (lay.person.absent, lay.person.present) == (default.person.absent, default.person.present)


def test_kitchen_l_conforms() -> None:
    report = check_world(kitchen_l, primitive_args=KITCHEN_ARGS, ticks=150)
    assert "determinism" in report.checks and "cancel navigate" in report.checks
    assert report.not_run == []


def test_the_shipped_plans_validate_against_it() -> None:
    plans = [str(shipped("plans", n)) for n in ("set_table.yaml", "cook_pasta.yaml", "random_navigation.yaml",
                                                 "clean_floor.yaml")]
    res = runner.invoke(app, ["spec", "validate", "--world", "kitchen_l", *plans])
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize("plan, args, navigations", [
    ("set_table.yaml", None, 7), ("cook_pasta.yaml", None, 10), ("random_navigation.yaml", {"n": 5}, 5)])
def test_the_figure7_plans_run_in_it(tmp_path: Path, plan: str, args: dict[str, int] | None,
                                     navigations: int) -> None:
    from roll_cli.stages.run import collect

    res = collect([shipped("specs", "navigation_time.yaml")], shipped("plans", plan), str(tmp_path / "s.db"),
                  runs=1, seed=3, args=args, trace=False, world_file="kitchen_l")
    assert res.succeeded == 1, [r.json for r in res.runs]
    assert sum(c["activations"] for c in res.counts().values()) >= navigations - (2 if args else 0)
