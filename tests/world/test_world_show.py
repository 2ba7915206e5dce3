"""``roll world show --run``: the run must exist, and its path is drawn on its own world."""

from __future__ import annotations

import json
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
    assert drawn.run == small and drawn.path_points == 2  # the start and the navigation's end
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


@pytest.mark.parametrize("world, message", [("garage", "not a layout under data/worlds"),
                                            ("toy", "toy world, which has no map")])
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
