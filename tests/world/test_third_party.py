"""A world roll has never seen: the fixture package ``tests/fixtures/roll_grid_world``
(gridbot, a battery-powered point robot on a grid), installed with pip into a temporary
directory and found by the real entry-point machinery of a ``roll`` subprocess. The
automata, the store, abstraction and learning work in it unchanged."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "roll_grid_world"
SPECS = FIXTURE / "roll_specs"
ROLL = [sys.executable, "-m", "roll_cli"]


def _install(target: Path) -> None:
    """``pip install --no-deps --target`` of a copy of the fixture (a build writes
    ``build/`` and ``*.egg-info`` beside the sources); without a package index to build it
    with (setuptools), the same layout by hand: the package and its ``.dist-info`` with
    ``METADATA`` and ``entry_points.txt``, which is all that entry points are read from."""
    src = target.parent / f"{target.name}-src"
    shutil.copytree(FIXTURE, src, ignore=shutil.ignore_patterns("__pycache__", "build", "*.egg-info"))
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target",
                          str(target), str(src)], capture_output=True, text=True, timeout=300)
    if res.returncode == 0:
        return
    meta = tomllib.loads((FIXTURE / "pyproject.toml").read_text())["project"]
    shutil.copytree(FIXTURE / "roll_grid_world", target / "roll_grid_world")
    info = target / f"roll_grid_world-{meta['version']}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {meta['name']}\nVersion: {meta['version']}\n")
    points = meta["entry-points"]["roll.worlds"]
    (info / "entry_points.txt").write_text("[roll.worlds]\n" + "".join(f"{k} = {v}\n" for k, v in points.items()))


@pytest.fixture(scope="module")
def gridbot(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The environment of a roll that has the gridbot package installed."""
    target = tmp_path_factory.mktemp("site")
    _install(target)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(target), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("ROLL_STORE", None)
    env["COLUMNS"] = "80"
    return env


def _roll(env: dict[str, str], cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*ROLL, *args], env=env, cwd=cwd, capture_output=True, text=True, timeout=300)


def test_roll_lists_the_third_party_world_with_its_entry_point(gridbot: dict[str, str], tmp_path: Path) -> None:
    res = _roll(gridbot, tmp_path, "world", "list", "--json")
    assert res.returncode == 0, res.stderr
    rows = {r["name"]: r for r in json.loads(res.stdout)}
    assert {"kitchen", "kitchen_small", "toy", "gridbot"} <= set(rows)
    grid = rows["gridbot"]
    assert grid["entry_point"] == "roll_grid_world:make_world"
    assert grid["distribution"] == "roll-grid-world"
    assert grid["fluents"] == {"cell": "sequence", "battery": "number", "clock": "number", "driving": "bool"}
    assert grid["primitives"] == ["drive-to", "charge"]
    assert grid["error"] is None
    table = _roll(gridbot, tmp_path, "world", "list")
    assert "gridbot" in table.stdout and max(len(ln) for ln in table.stdout.splitlines()) <= 80


def test_an_unknown_world_name_lists_the_third_party_world(gridbot: dict[str, str], tmp_path: Path) -> None:
    res = _roll(gridbot, tmp_path, "run", str(SPECS / "patrol.yaml"), "--world", "gridbto",
                "--store", f"sqlite:///{tmp_path / 'x.db'}")
    assert res.returncode == 2
    assert "registered by another package (gridbot)" in res.stderr
    assert not (tmp_path / "x.db").exists()


def test_plans_collect_abstract_and_learn_run_in_the_third_party_world(gridbot: dict[str, str],
                                                                         tmp_path: Path) -> None:
    store = f"sqlite:///{tmp_path / 'grid.db'}"
    files = [str(p) for p in sorted(SPECS.rglob("*.yaml"))]
    check = _roll(gridbot, tmp_path, "spec", "validate", *files, "--world", "gridbot")
    assert check.returncode == 0, check.stdout + check.stderr

    run = _roll(gridbot, tmp_path, "run", str(SPECS / "patrol.yaml"), "--world", "gridbot", "--store", store,
                "--json")
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["status"] == "succeeded" and out["result"] == 2
    assert out["tasks_per_primitive"] == {"drive-to": 10, "charge": 2}

    col = _roll(gridbot, tmp_path, "collect", "--spec", str(SPECS / "drives.yaml"), "--plan",
                str(SPECS / "patrol.yaml"), "--world", "gridbot", "--runs", "3", "--seed", "1", "--store", store,
                "--json")
    assert col.returncode == 0, col.stderr
    runs = json.loads(col.stdout)["runs"]
    assert [r["stored_by_automaton"] for r in runs] == [{"drive": 10}] * 3

    from roll_cli.store import open_store

    st = open_store(store, readonly=True)
    try:
        assert {st.run(r["run_id"]).world for r in runs} == {"gridbot"}
        cols, rows = st.flatten("drive")
        got = [dict(zip(cols, r, strict=True)) for r in rows]
        assert len(got) == 30
        blocked = [g for g in got if g["failure_class"] == "blocked"]
        assert len(blocked) == 6  # every round's first try: the shelf is behind the wall
        assert all(g["start@begin"] == [0, 0] and g["goal@begin"] == [6, 1] for g in blocked)
        ok = [g for g in got if g["outcome"] == "succeeded"]
        assert all(g["reached@end"] == g["goal@begin"] for g in ok)
        # seeded slip: durations differ for the same drive, and repeat with the seed
        bench = [g["duration"] for g in ok if g["goal@begin"] == [2, 5]]
        assert len(set(bench)) > 1
    finally:
        st.close()

    ab = _roll(gridbot, tmp_path, "abstract", "--spec", str(SPECS / "abstract" / "drive.yaml"), "--store", store,
               "--json")
    assert ab.returncode == 0, ab.stderr
    learn = _roll(gridbot, tmp_path, "learn", "--spec", str(SPECS / "learn" / "drive_time.yaml"), "--store", store,
                  "--json")
    assert learn.returncode == 0, learn.stderr
    model = json.loads(learn.stdout)
    assert model["training_rows"] == 24 and model["kind"] == "regression"

    timed = _roll(gridbot, tmp_path, "run", str(SPECS / "timed_drive.yaml"), "--world", "gridbot", "--store",
                  store, "--json")
    assert timed.returncode == 0, timed.stderr
    served = json.loads(timed.stdout)
    assert served["learned_calls"][0]["function"] == "drive_time"
    assert served["learned_calls"][0]["model"] == "drive_time"
    assert isinstance(served["result"], float) and served["result"] > 0


def test_the_third_party_world_passes_the_conformance_kit(gridbot: dict[str, str], tmp_path: Path) -> None:
    code = ("from roll_grid_world import make_world\n"
            "from roll_cli.world import check_world\n"
            "r = check_world(make_world, primitive_args={'drive-to': {'cell': [2, 5]}, 'charge': {'amount': 5}})\n"
            "print(','.join(r.checks))\n")
    res = subprocess.run([sys.executable, "-c", code], env=gridbot, cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert "determinism" in res.stdout and "cancel drive-to" in res.stdout
