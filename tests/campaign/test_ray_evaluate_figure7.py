"""``roll evaluate --runs`` and ``roll experiment figure7`` on a real local Ray cluster
(started by the test, its folders in a temp dir of its own): the evaluation's stored rows
(runs, task trees, evaluations, ids included) equal the in-process evaluation's, and
Figure 7's ``figure7.csv`` is the local executor's, byte for byte.

Skipped without Ray unless ``ROLL_REQUIRE_RAY=1`` (CI sets it: then they fail)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.campaign.common import local_ray, roll_json
from tests.campaign.evaluation_project import copy_store, evaluate_args, rows, trained_store

pytestmark = pytest.mark.timeout(900)




@pytest.fixture(scope="module")
def ray_cluster() -> Iterator[Any]:
    """A local Ray cluster of 4 logical CPUs for this module (Figure 7 with ``--jobs 4``
    runs both seeds at once, each with its step-2 actor); shut down and its folder
    removed after."""
    with local_ray(4, "rr") as ray:
        yield ray


def test_ray_evaluation_stores_what_the_in_process_one_stores(ray_cluster: Any, tmp_path: Path) -> None:
    plan, base = trained_store(tmp_path)
    here, pool, on_ray = (copy_store(base, tmp_path / f"{n}.db") for n in ("here", "pool", "ray"))
    a = roll_json(*evaluate_args(plan, here, 5, "--executor", "local", "--jobs", "1"))
    b = roll_json(*evaluate_args(plan, pool, 5, "--executor", "local", "--jobs", "2"))
    c = roll_json(*evaluate_args(plan, on_ray, 5, "--executor", "ray", "--jobs", "2"))
    assert a["seeds"] == [1_000_000 + i for i in range(5)] and a["tasks"] > 0
    assert a == b == c  # scores, run ids, seeds, evaluation ids: and --json stayed JSON under Ray
    want = rows(here)
    assert len(want["evaluations"]) == 5 and want["tasks"]
    assert rows(pool) == want
    assert rows(on_ray) == want


@pytest.mark.slow
def test_figure7_on_ray_writes_the_local_executors_csv(ray_cluster: Any, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Two seeds, three iterations, the switch after two (claim 3's second reading
    included); 5 random navigations a step 2 (the option the other short figure7 tests
    use). Locally (``--jobs 2``) the seeds run in two processes, each seed's steps in
    turn; on Ray with ``--jobs 4`` both seeds are tasks at once and each iteration's
    step 2 runs beside step 1, in the seed's actor."""
    monkeypatch.chdir(tmp_path)  # relative --out: Ray's workers must get it absolute
    short = ["experiment", "figure7", "--seeds", "1,2", "--iterations", "3", "--switch-at", "2",
             "--artificial", "5"]
    local = roll_json(*short, "--jobs", "2", "--executor", "local", "--out", "local")
    on_ray = roll_json(*short, "--jobs", "4", "--executor", "ray", "--out", "ray")
    csv = (tmp_path / "local" / "figure7.csv").read_bytes()
    assert csv.count(b"\n") == 1 + 2 * 3 * 3
    assert (tmp_path / "ray" / "figure7.csv").read_bytes() == csv
    assert (tmp_path / "ray" / "second-reading.csv").read_bytes() == (tmp_path / "local" / "second-reading.csv").read_bytes()
    assert on_ray["rows"] == local["rows"] and on_ray["second_reading"] == local["second_reading"]
    assert on_ray["command"].endswith("--jobs 4 --executor ray --out ray")
