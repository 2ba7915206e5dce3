"""The statistics and the task-context analysis on hand-made inputs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sst

from roll_cli.behaviour import analyse, observations
from roll_cli.behaviour import stats as st
from roll_cli.core.enums import TaskKind, TaskStatus
from roll_cli.core.errors import SpecError
from roll_cli.core.records import TaskRecord


def test_multiple_testing_corrections_by_hand() -> None:
    p = [0.01, 0.04, 0.03, 0.005]
    # Holm: sorted 0.005*4, 0.01*3, 0.03*2, 0.04*1, made monotone
    assert st.adjust(p, "holm") == pytest.approx([0.03, 0.06, 0.06, 0.02])
    # BH: sorted 0.005*4/1, 0.01*4/2, 0.03*4/3, 0.04*4/4, monotone from the top
    assert st.adjust(p, "bh") == pytest.approx([0.02, 0.04, 0.04, 0.02])
    assert st.adjust([], "bh") == []
    with pytest.raises(SpecError, match="bh"):
        st.adjust(p, "sidak")


def test_tests_and_effect_sizes() -> None:
    f = st.fisher_failure(8, 8, 0, 14)
    assert f["p"] == pytest.approx(sst.fisher_exact([[8, 0], [0, 14]]).pvalue)
    assert f["risk_difference"] == 1.0 and f["odds_ratio"] > 100
    m = st.mann_whitney([5, 6, 7], [1, 2, 3, 4])
    assert m["rank_biserial"] == 1.0 and m["median_a"] == 6.0 and m["median_ratio"] == pytest.approx(6 / 2.5)
    assert st.mann_whitney([1, 1], [1, 1, 1])["p"] == 1.0


def test_fit_picks_the_generating_family() -> None:
    rng = np.random.default_rng(0)
    g = st.fit_duration(rng.gamma(2.0, 1.5, size=3000))
    assert g["family"] == "gamma" and g["params"]["a"] == pytest.approx(2.0, rel=0.1)
    n = st.fit_duration(rng.normal(0.0, 1.0, size=500))  # non-positive values: normal only
    assert n["family"] == "normal" and [c["family"] for c in n["candidates"]] == ["normal"]
    assert st.fit_duration([1.0, 1.0, 1.0]) is None and st.fit_duration([1.0, 2.0]) is None


def _t(i: int, parent: int | None, path: str, kind: TaskKind, status: TaskStatus = TaskStatus.SUCCEEDED,
       dur: float | None = 1.0) -> TaskRecord:
    name = path.rsplit("/", 1)[-1]
    return TaskRecord(id=i, parent_id=parent, path=path, kind=kind, name=name, label=None, args={"x": 1},
                      status=status, failure_class="boom" if status is TaskStatus.FAILED else None,
                      failure_message=None, t_begin=0.0, t_end=None if dur is None else dur)


def test_contexts_are_paths_of_plan_tasks_and_only_ended_tasks_count() -> None:
    P, C = TaskKind.PLAN, TaskKind.PRIMITIVE
    tasks = [_t(1, None, "/top", P), _t(2, 1, "/top/seq", TaskKind.SEQ), _t(3, 2, "/top/go", P),
             _t(4, 3, "/top/go/nav", C), _t(5, 3, "/top/go/nav", C, TaskStatus.CANCELLED),
             _t(6, 3, "/top/go/nav", C, TaskStatus.FAILED, 0.5), _t(7, 3, "/top/go/nav", C, dur=None)]
    obs = observations([(1, tasks)])
    assert [(o.name, o.context, o.failed) for o in obs] == [
        ("top", "/", False), ("go", "/top", False), ("nav", "/top/go", False), ("nav", "/top/go", True)]


def test_analyse_finds_nothing_in_homogeneous_data() -> None:
    P, C = TaskKind.PLAN, TaskKind.PRIMITIVE
    runs = []
    rng = np.random.default_rng(1)
    for r in range(6):
        tasks = [_t(1, None, "/top", P)]
        i = 2
        for ctx in ("a", "b"):
            tasks.append(_t(i, 1, f"/top/{ctx}", P))
            parent = i
            i += 1
            for _ in range(5):
                failed = rng.random() < 0.2
                tasks.append(_t(i, parent, f"/top/{ctx}/nav", C, TaskStatus.FAILED if failed else TaskStatus.SUCCEEDED,
                                float(rng.uniform(1, 2))))
                i += 1
        runs.append((r, tasks))
    res = analyse(observations(runs), min_count=5)
    assert res.findings == [] and res.tested >= 2 and all(not f.significant for f in res.candidates)
