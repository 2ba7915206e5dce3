"""``roll world show --run``: the run must exist, and its path is drawn on its own world."""

from __future__ import annotations

import json
import math
import struct
from datetime import UTC, datetime
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.core.enums import RunStatus, TaskKind, TaskStatus
from roll_cli.core.errors import SpecError, StoreError
from roll_cli.core.records import RunInfo, RunSummary, TaskRecord
from roll_cli.stages.specs import draw_world_map
from roll_cli.store import open_store
from tests.world._kitchen import KITCHEN, SMALL

runner = CliRunner()


@pytest.fixture(autouse=True)
def _no_env_store(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROLL_STORE", raising=False)


def _stored_run(url: str, world: str) -> int:
    """A finished run in ``world`` with one navigation to (1.0, 1.5)."""
    info = RunInfo(plan="go", plan_file="plans/go.yaml", world=world, seed=1, args={})
    nav = TaskRecord(1, None, "/go/navigate", TaskKind.PRIMITIVE, "navigate", None, {"goal": "x"},
                     TaskStatus.SUCCEEDED, None, None, 0.0, 3.0, {"x": 1.0, "y": 1.5, "z": 0.0, "yaw": 0.0})
    with open_store(url) as s:
        run_id = s.begin_run(info, datetime.now(UTC))
        s.finish_run(run_id, RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=3.0, ticks=30,
                                        tasks=(nav,)), [])
    return run_id


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    return int(w), int(h)


def _show(*args: str) -> tuple[int, str, str]:
    r = runner.invoke(app, ["world", "show", *args], env={"COLUMNS": "200"})
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    return r.exit_code, r.stdout, r.stderr


def test_unknown_run_is_an_error_and_writes_nothing(store_url: str, tmp_path: Path) -> None:
    _stored_run(store_url, "kitchen")
    out = tmp_path / "map.png"
    code, _, err = _show("--store", store_url, "--run", "99", "--out", str(out))
    assert code == 2 and "no run 99" in err and "Traceback" not in err
    assert not out.exists()
    with pytest.raises(StoreError, match="no run 99"):
        draw_world_map(None, out, run_id=99, store_url=store_url)
    assert not out.exists()


def test_path_is_drawn_on_the_runs_own_world(store_url: str, tmp_path: Path) -> None:
    small = _stored_run(store_url, "kitchen-small")
    kitchen = _stored_run(store_url, "kitchen")
    plain_small, plain_kitchen = tmp_path / "small.png", tmp_path / "kitchen.png"
    assert _show("--world", str(SMALL), "--out", str(plain_small))[0] == 0
    assert _show("--out", str(plain_kitchen))[0] == 0
    assert _png_size(plain_small) != _png_size(plain_kitchen)  # the rooms differ in size

    out = tmp_path / "run-small.png"
    code, _, err = _show("--store", store_url, "--run", str(small), "--out", str(out))
    assert code == 0, err
    assert _png_size(out) == _png_size(plain_small)  # not the default kitchen
    drawn = draw_world_map(None, tmp_path / "again.png", run_id=small, store_url=store_url)
    assert Path(drawn.world).resolve() == SMALL.resolve() and drawn.world_name == "kitchen-small"
    # no trace: the navigation's end pose as a marker, no driven path
    assert drawn.run == small and drawn.path_points == 0 and drawn.end_poses == 1
    assert drawn.shows == "navigation-end-poses"
    assert json.loads(json.dumps(drawn.to_json()))["world"] == drawn.world

    out = tmp_path / "run-kitchen.png"
    code, _, err = _show("--store", store_url, "--run", str(kitchen), "--world", str(KITCHEN), "--out", str(out))
    assert code == 0, err
    assert _png_size(out) == _png_size(plain_kitchen)


def test_a_world_other_than_the_runs_is_refused(store_url: str, tmp_path: Path) -> None:
    small = _stored_run(store_url, "kitchen-small")
    out = tmp_path / "map.png"
    code, _, err = _show("--store", store_url, "--run", str(small), "--world", str(KITCHEN), "--out", str(out))
    assert code == 2 and "'kitchen-small'" in err and "'kitchen'" in err and str(KITCHEN) in err
    assert not out.exists()


@pytest.mark.parametrize("world, message", [("garage", "which is not a layout under")])
def test_a_run_whose_world_cannot_be_drawn(store_url: str, tmp_path: Path, world: str, message: str) -> None:
    run_id = _stored_run(store_url, world)
    out = tmp_path / "map.png"
    code, _, err = _show("--store", store_url, "--run", str(run_id), "--out", str(out))
    assert code == 2 and message in err, err
    assert not out.exists()
    with pytest.raises(SpecError, match=message):
        draw_world_map(None, out, run_id=run_id, store_url=store_url)


def test_a_world_file_of_the_runs_name_elsewhere_is_accepted(store_url: str, tmp_path: Path) -> None:
    run_id = _stored_run(store_url, "garage")
    garage = tmp_path / "garage.yaml"
    garage.write_text(SMALL.read_text().replace("name: kitchen-small", "name: garage")
                      .replace("urdf: ../robots/b21.urdf", f"urdf: {SMALL.parents[1] / 'robots' / 'b21.urdf'}"))
    out = tmp_path / "map.png"
    code, _, err = _show("--store", store_url, "--run", str(run_id), "--world", str(garage), "--out", str(out))
    assert code == 0, err
    plain = tmp_path / "plain.png"
    assert _show("--world", str(SMALL), "--out", str(plain))[0] == 0
    assert _png_size(out) == _png_size(plain)  # the garage is the galley's room
    assert draw_world_map(str(garage), tmp_path / "b.png", run_id=run_id, store_url=store_url).world_name == "garage"


# -- the toy world, driven paths, rotated furniture (issue 13) ------------------------------

TOY_PLAN = """
plans:
  tour:
    body:
      - navigate: {goal: "'counter'"}
      - navigate: {goal: "'table'"}
      - navigate: {goal: "'sink'"}
"""
TOY_SPEC = """
automata:
  - automaton: drive
    invariant: {plan-execution: navigate}
    end:
      reached: fluent("robot")
"""


def test_the_toy_world_is_drawn(tmp_path: Path) -> None:
    out = tmp_path / "toy.png"
    code, _, err = _show("--world", "toy", "--out", str(out), "--json")
    assert code == 0, err
    assert _png_size(out)[0] > 200
    drawn = draw_world_map("toy", tmp_path / "again.png")
    assert (drawn.world, drawn.world_name, drawn.shows) == ("toy", "toy", None)


def test_a_toy_run_is_drawn_on_the_toy_map(store_url: str, tmp_path: Path) -> None:
    run_id = _stored_run(store_url, "toy")
    out = tmp_path / "map.png"
    code, _, err = _show("--store", store_url, "--run", str(run_id), "--out", str(out))
    assert code == 0, err
    drawn = draw_world_map(None, tmp_path / "b.png", run_id=run_id, store_url=store_url)
    assert drawn.world == "toy" and drawn.end_poses == 1
    with pytest.raises(SpecError, match="ran in world 'toy'"):
        draw_world_map(str(SMALL), tmp_path / "c.png", run_id=run_id, store_url=store_url)


def _collect(store_url: str, tmp_path: Path, *extra: str) -> int:
    plan, spec = tmp_path / "tour.yaml", tmp_path / "drive.yaml"
    plan.write_text(TOY_PLAN)
    spec.write_text(TOY_SPEC)
    r = runner.invoke(app, ["collect", "--spec", str(spec), "--plan", str(plan), "--world", "toy",
                            "--store", store_url, "--json", *extra])
    assert r.exit_code == 0, r.output
    (run,) = json.loads(r.stdout)["runs"]
    assert json.loads(r.stdout)["experiences"] == {"drive": 3}  # the trace is not among them
    return int(run["run_id"])


def test_collect_records_the_driven_path_unless_no_trace(store_url: str, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    traced = _collect(store_url, tmp_path)
    plain = _collect(store_url, tmp_path, "--no-trace")
    with open_store(store_url) as s:
        assert s.experience_counts(traced).get("robot-path") == 1
        assert "robot-path" not in s.experience_counts(plain)
    a = draw_world_map(None, tmp_path / "a.png", run_id=traced, store_url=store_url)
    assert a.shows == "driven-path" and a.path_points > 3 and a.end_poses == 0
    b = draw_world_map(None, tmp_path / "b.png", run_id=plain, store_url=store_url)
    assert b.shows == "navigation-end-poses" and b.path_points == 0 and b.end_poses == 3
    assert json.loads(json.dumps(b.to_json()))["shows"] == "navigation-end-poses"


def test_a_kitchen_collect_run_shows_the_path_around_the_furniture(store_url: str, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Set the table: the drawn path is the robot's sampled pose, never inside the table
    or a chair (straight lines between the end poses cross the table)."""
    from roll_cli.stages.run import collect
    from roll_cli.world.kitchen import load_layout

    root = KITCHEN.parents[2]
    monkeypatch.chdir(root)
    res = collect([root / "specs/navigation_time.yaml"], root / "plans/set_table.yaml", store_url, runs=1, seed=0)
    run_id = res.runs[0].run_id
    drawn = draw_world_map(None, tmp_path / "map.png", run_id=run_id, store_url=store_url)
    assert drawn.shows == "driven-path" and drawn.path_points > 50
    with open_store(store_url) as s:
        path = s.pose_track(run_id, ["robot-path"])
    layout = load_layout(KITCHEN)
    boxes = [(f.pose.x - f.size[0] / 2, f.pose.y - f.size[1] / 2, f.pose.x + f.size[0] / 2, f.pose.y + f.size[1] / 2)
             for f in layout.furniture if f.kind in ("table", "chair")]
    assert all(f.pose.yaw == 0 for f in layout.furniture)
    inside = [(x, y) for x, y in path for x0, y0, x1, y1 in boxes if x0 < x < x1 and y0 < y < y1]
    assert inside == []


def test_objects_on_rotated_furniture_are_drawn_where_the_simulation_puts_them(tmp_path: Path) -> None:
    from roll_cli.world.kitchen import load_layout, load_world
    from roll_cli.world.kitchen.render import OBJECTS_LABEL, draw_map
    from tests.world._kitchen import layout_variant

    variant = layout_variant(tmp_path, {
        "pose: {x: 2.5, y: 2.0}": "pose: {x: 2.5, y: 2.0, yaw: 0.6}",  # the table, turned
        "at: counter, offset: [-0.25, -0.15]": "at: table, offset: [0.4, 0.2]",
        "at: counter, offset: [0.25, -0.15]": "at: table, offset: [-0.3, 0.1]",
        "at: cupboard, offset: [-0.15, 0.0]": "at: table, offset: [0.0, -0.3]",
        "placement: 0.015": "placement: 0.0",  # no placement noise: the nominal poses
    })
    layout = load_layout(variant)
    (line,) = [ln for ln in draw_map(layout).axes[0].get_lines() if ln.get_label() == OBJECTS_LABEL]
    drawn = dict(zip([o.name for o in layout.objects], zip(line.get_xdata(), line.get_ydata(), strict=True),
                     strict=True))
    world = load_world(str(variant))  # pybullet, DIRECT mode
    try:
        simulated = {n: (p.x, p.y) for n, p in world.fluent("objects").items()}
    finally:
        world.close()
    assert set(drawn) == set(simulated)
    for name in ("cup-1", "cup-2", "pasta"):  # on the turned table: 4 to 23 cm from the unrotated offset
        assert math.dist(drawn[name], simulated[name]) < 0.005, name
    for name, xy in drawn.items():
        assert math.dist(xy, simulated[name]) < 0.005, name
