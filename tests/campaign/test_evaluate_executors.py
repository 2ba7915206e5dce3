"""``roll evaluate --runs N --jobs K --executor local|ray`` and ``roll experiment figure7
--executor``: the evaluation's runs fan out as a campaign's (run i has seed SEED+i,
whichever worker makes it), and the store's rows (runs, task trees, evaluations, ids
included) are those of the in-process evaluation; bad options are one line, exit 2,
nothing written. The Ray executor's equality is in ``test_ray_evaluate_figure7.py``."""

from __future__ import annotations

import builtins
import json
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.campaign.common import roll, roll_json
from tests.campaign.evaluation_project import copy_store, evaluate_args, rows, trained_store

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path]]:
    yield trained_store(tmp_path_factory.mktemp("evaluate"))


def test_local_workers_store_what_the_in_process_evaluation_stores(trained: tuple[Path, Path],
                                                                   tmp_path: Path) -> None:
    plan, base = trained
    one, two = copy_store(base, tmp_path / "one.db"), copy_store(base, tmp_path / "two.db")
    a = roll_json(*evaluate_args(plan, one, 5))
    b = roll_json(*evaluate_args(plan, two, 5, "--jobs", "2"))
    assert a == b  # scores, run ids, seeds, evaluation ids
    assert a["seeds"] == [1_000_000 + i for i in range(5)] and a["tasks"] > 0
    ra, rb = rows(one), rows(two)
    assert len(ra["evaluations"]) == 5 and len(ra["runs"]) == 4 + 5 and ra["tasks"]
    assert ra == rb
    # the evaluation runs store no experience (held-out data): only the 4 collected runs' are there
    assert {e[1] for e in rb["experiences"]} == {1, 2, 3, 4}


def _no_ray(monkeypatch: pytest.MonkeyPatch) -> None:
    real = builtins.__import__

    def no_ray(name: str, *a: object, **k: object) -> object:
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real(name, *a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_ray)
    monkeypatch.delitem(sys.modules, "ray", raising=False)


def _one_error_line(code: int, err: str) -> str:
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


@pytest.mark.parametrize(("extra", "words"), [
    (["--executor", "spark"], "--executor must be one of local, ray, not 'spark'"),
    (["--jobs", "0"], "--jobs"),
])
def test_bad_evaluate_options_are_one_line_exit_2_nothing_written(trained: tuple[Path, Path], tmp_path: Path,
                                                                  extra: list[str], words: str) -> None:
    plan, base = trained
    db = copy_store(base, tmp_path / "x.db")
    before = rows(db)
    code, _out, err = roll(*evaluate_args(plan, db, 2, *extra))
    if extra[0] == "--executor":
        assert words in _one_error_line(code, err)
    else:  # click's range check, its usage error
        assert code == 2 and words in err
    assert rows(db) == before


def test_evaluate_json_error_and_in_memory_store(trained: tuple[Path, Path]) -> None:
    plan, _base = trained
    code, out, err = roll(*evaluate_args(plan, Path("x"), 2, "--executor", "spark"), "--json")
    assert code == 2 and json.loads(out)["error"]["message"].startswith("--executor must be one of")
    code, _out, err = roll(*evaluate_args(plan, Path("x"), 2)[:-2], "--store", "sqlite://", "--jobs", "2")
    assert "in-memory store cannot be shared with workers" in _one_error_line(code, err)


def test_executor_ray_without_ray_names_the_pip_command(trained: tuple[Path, Path], tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    plan, base = trained
    db = copy_store(base, tmp_path / "n.db")
    before = rows(db)
    _no_ray(monkeypatch)
    code, _out, err = roll(*evaluate_args(plan, db, 2, "--executor", "ray", "--jobs", "2"))
    assert "pip install 'roll-cli[ray]'" in _one_error_line(code, err)
    assert rows(db) == before
    out = tmp_path / "f7"
    code, _o, err = roll("experiment", "figure7", "--seeds", "1", "--iterations", "1", "--executor", "ray",
                         "--out", str(out))
    assert "pip install 'roll-cli[ray]'" in _one_error_line(code, err)
    assert not out.exists()


@pytest.mark.parametrize("extra", [["--executor", "spark"], ["--jobs", "0"]])
def test_bad_figure7_options_write_nothing(tmp_path: Path, extra: list[str]) -> None:
    out = tmp_path / "f7"
    code, _o, err = roll("experiment", "figure7", "--seeds", "1", "--iterations", "1", *extra, "--out", str(out))
    assert code == 2, err
    if extra[0] == "--executor":
        assert "--executor must be one of local, ray, not 'spark'" in _one_error_line(code, err)
    assert not out.exists()
