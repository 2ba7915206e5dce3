"""Round trips, spec-hash separation, flatten, abstractions, models, evaluations, prune.

Every test runs on a real SQLite file and a real PostgreSQL schema (``store_url``).
"""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta

import pytest
import sqlalchemy as sa

from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.errors import StoreError
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum, Experience
from roll_cli.store import FLAT_META, ExperienceStore, open_store
from tests.store import factory

H1 = "a" * 64
H2 = "b" * 64


@pytest.fixture
def store(store_url: str):  # type: ignore[no-untyped-def]
    s = open_store(store_url)
    yield s
    s.close()


def _write(store: ExperienceStore, spec_hash: str = H1, **kw) -> tuple[int, list[int], list[Experience]]:  # type: ignore[no-untyped-def]
    sid = store.register_spec("experience", "kitchen", spec_hash, factory.SPEC_TEXT)
    run_id = store.begin_run(factory.info(), datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC))
    exps = factory.tree(spec_hash, **kw)
    ids = store.finish_run(run_id, factory.summary(), exps, {spec_hash: sid}, datetime(2026, 1, 2, 3, 5, 0, tzinfo=UTC))
    return run_id, ids, exps


def test_run_round_trip(store: ExperienceStore) -> None:
    run_id, ids, exps = _write(store)
    r = store.run(run_id)
    assert (r.plan, r.plan_file, r.world, r.seed, r.args) == ("set-the-table", "plans/kitchen.yaml", "kitchen", 7, {})
    assert r.status is RunStatus.FAILED and r.complete and not r.incomplete
    assert r.wall_start == datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)
    assert r.wall_end == datetime(2026, 1, 2, 3, 5, 0, tzinfo=UTC)
    assert (r.sim_time, r.ticks, r.failure_class, r.failure_message) == (4.5, 45, "grip-too-heavy", "too heavy")
    assert r.result == {"placed": 1} and r.listener_errors == ("a listener failed",)
    assert r.n_experiences == len(exps) == 6 and r.roll_version
    assert [x.id for x in store.runs()] == [run_id]
    assert store.tasks(run_id) == list(factory.task_tree())
    with pytest.raises(StoreError, match="no run"):
        store.run(run_id + 100)


def test_begin_run_is_committed_at_once_and_shown_incomplete(store: ExperienceStore, store_url: str) -> None:
    run_id = store.begin_run(factory.info(), datetime.now(UTC))
    other = open_store(store_url, create=False)  # another connection pool sees it
    try:
        r = other.run(run_id)
        assert r.status is RunStatus.RUNNING and r.wall_end is None and r.incomplete
        assert other.stats().runs_incomplete == 1
    finally:
        other.close()


def test_experience_round_trip_all_kinds(store: ExperienceStore) -> None:
    run_id, ids, exps = _write(store)
    by_key = dict(zip([e.key for e in exps], ids, strict=True))
    roots = store.experiences("place", H1)
    assert [r.occurrence for r in roots] == [0, 1]
    for root in roots:
        src = next(e for e in exps if by_key[e.key] == root.id)
        assert root.run_id == run_id and root.parent_id is None and root.spec_hash == H1
        assert (root.t_begin, root.t_end, root.outcome, root.task_id) == (src.t_begin, src.t_end, src.outcome, 1)
        assert len(root.data) == len(src.data)
        for got, want in zip(root.data, src.data, strict=True):
            assert (got.name, got.event, got.t, got.seq) == (want.name, want.event, want.t, want.seq)
            if isinstance(want.value, float) and math.isnan(want.value):
                assert isinstance(got.value, float) and math.isnan(got.value)  # NaN survives as a float
            else:
                assert got.value == want.value and type(got.value) is type(want.value) or (
                    isinstance(want.value, int) and got.value == float(want.value))
        assert isinstance(root.value("robot", DataEvent.BEGIN), Pose)
        assert root.value("where") == {"place": "table", "xs": [1, 2.5, "a"]}
        assert root.value("ok") is True and root.value("none", default="x") is None
        kids = root.children
        assert [k.automaton for k in kids] == ["place/grip", "place/grip"]
        assert all(k.parent_id == root.id for k in kids) and [k.occurrence for k in kids] == [0, 1]
        assert [d.value for d in kids[0].samples("dist")] == [0.3, 0.2, 0.1]
        assert kids[0].value("tag", "begin") == f"p{root.occurrence}g0"
    # the cut-off grip has no end
    assert roots[1].children[1].t_end is None and roots[1].children[1].duration is None
    # a child automaton is selectable by its path, and without children
    grips = store.experiences("place/grip", with_children=False)
    assert len(grips) == 4 and all(g.children == () for g in grips)
    assert store.experience(roots[0].id).children == roots[0].children
    # ids were assigned parents first even where a child came first in the batch
    assert all(k.id > r.id for r in roots for k in r.children)


def test_spec_hash_separation(store: ExperienceStore) -> None:
    _write(store, H1, n_places=3)
    _write(store, H2, n_places=1)
    assert len(store.experiences("place", H1)) == 3
    assert len(store.experiences("place", H2)) == 1
    assert len(store.experiences("place")) == 1  # default: the newest activation's version only
    assert {e.spec_hash for e in store.experiences("place/grip", H1)} == {H1}
    assert store.spec_hashes("place") == [(H2, 1), (H1, 3)]
    cols, rows = store.flatten("place", H1)
    assert len(rows) == 3 and {r[cols.index("spec_hash")] for r in rows} == {H1}
    assert store.experiences("place", "c" * 64) == []


def test_unregistered_spec_writes_nothing(store: ExperienceStore) -> None:
    run_id = store.begin_run(factory.info(), datetime.now(UTC))
    with pytest.raises(StoreError, match="unregistered spec"):
        store.finish_run(run_id, factory.summary(), factory.tree("f" * 64), {}, datetime.now(UTC))
    assert store.run(run_id).status is RunStatus.RUNNING and store.tasks(run_id) == []
    other = store.register_spec("experience", "other", H2, "y")
    with pytest.raises(StoreError, match="other content"):
        store.finish_run(run_id, factory.summary(), factory.tree(H1), {H1: other})
    assert store.stats().experiences == 0


def test_bad_batches_are_refused(store: ExperienceStore) -> None:
    sid = store.register_spec("experience", "kitchen", H1, "x")
    assert store.register_spec("experience", "kitchen", H1, "x") == sid  # idempotent
    run_id = store.begin_run(factory.info(), datetime.now(UTC))
    orphan = Experience(5, "place/grip", H1, 99, 0, None, 0.0, 1.0, TaskStatus.SUCCEEDED)
    with pytest.raises(StoreError, match="parent 99"):
        store.finish_run(run_id, factory.summary(), [orphan], {H1: sid})
    twice = [Experience(1, "a", H1, None, 0, None, 0.0, 1.0, TaskStatus.SUCCEEDED)] * 2
    with pytest.raises(StoreError, match="twice"):
        store.finish_run(run_id, factory.summary(), twice, {H1: sid})
    with pytest.raises(StoreError, match="status running"):
        store.finish_run(run_id, factory.summary(status=RunStatus.RUNNING), [], {H1: sid})
    store.finish_run(run_id, factory.summary(), [], {H1: sid})
    with pytest.raises(StoreError, match="already finished"):
        store.finish_run(run_id, factory.summary(), [], {H1: sid})


def test_flatten(store: ExperienceStore) -> None:
    run_id, ids, exps = _write(store, n_places=2, grips_per_place=3)
    cols, rows = store.flatten("place/grip")
    assert cols[: len(FLAT_META)] == list(FLAT_META)
    assert cols[len(FLAT_META):] == ["tag@begin", "force@end", "dist@interval"]
    assert len(rows) == 6
    got = [dict(zip(cols, r, strict=True)) for r in rows]
    assert [g["tag@begin"] for g in got] == ["p0g0", "p0g1", "p0g2", "p1g0", "p1g1", "p1g2"]
    assert all(g["dist@interval"] == [0.3, 0.2, 0.1] for g in got)
    assert got[1]["force@end"] == 10.0 and got[1]["outcome"] == "failed" and got[1]["failure_class"] == "grip-too-heavy"
    assert got[0]["duration"] == pytest.approx(0.5) and got[-1]["t_end"] is None and got[-1]["duration"] is None
    assert got[0]["collected_at"] == datetime(2026, 1, 2, 3, 5, 0, tzinfo=UTC)
    assert all(g["run_id"] == run_id for g in got)
    cols2, rows2 = store.flatten("place", after_id=min(r[0] for r in store.flatten("place")[1]))
    assert len(rows2) == 1
    pc, pr = store.flatten("place")
    place = dict(zip(pc, pr[0], strict=True))
    assert place["robot@begin"] == Pose(1.0, 2.0, 0.0, 0.25) and place["robot@end"] == Pose(3.0, -1.5, 0.1, -3.0)
    assert place["count@begin"] == 3.0 and place["ok@end"] is True and place["none@end"] is None
    assert store.flatten("nobody") == (list(FLAT_META), [])


def test_dataframe_needs_pandas(store: ExperienceStore) -> None:
    _write(store)
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(StoreError, match="pandas"):
            store.dataframe("place")
        return
    df = store.dataframe("place")
    assert len(df) == 2 and "robot@begin" in df.columns


def test_pose_track_of_robot_poses(store: ExperienceStore) -> None:
    run_id, _, _ = _write(store)
    assert store.pose_track(run_id, store.pose_names(run_id, "robot")) == [(1.0, 2.0), (2.0, 2.0), (3.0, -1.5), (4.0, -1.5)]


def test_abstract_rows_and_watermark(store: ExperienceStore) -> None:
    assert store.abstract_watermark("abs", "h") is None
    n = store.write_abstract_rows("abs", "h", [(3, {"d": 1.0}), (3, {"d": 2.0}), (5, {"d": 3.0, "p": Pose(1, 2)})])
    assert n == 3
    assert store.write_abstract_rows("abs", "h", [(3, {"d": 9.0}), (7, {"d": 4.0})]) == 1  # 3 already there
    rows = store.abstract_rows("abs", "h")
    assert [(r.source_id, r.features["d"]) for r in rows] == [(3, 1.0), (3, 2.0), (5, 3.0), (7, 4.0)]
    assert rows[2].features["p"] == {"x": 1, "y": 2, "z": 0.0, "yaw": 0.0}
    assert [r.source_id for r in store.abstract_rows("abs", "h", after_source=5)] == [7]
    assert store.abstract_rows("abs", "other") == []
    assert store.abstract_watermark("abs", "h") == 7
    store.write_abstract_rows("abs", "h", [], watermark=12)
    assert store.abstract_watermark("abs", "h") == 12
    store.write_abstract_rows("abs", "h", [], watermark=4)  # never goes back
    assert store.abstract_watermark("abs", "h") == 12


def test_models(store: ExperienceStore) -> None:
    assert store.latest_model("m") is None
    blob = b"PK\x03\x04" + bytes(range(256)) * 10
    assert store.save_model("m", H1, blob, {"rmse": 0.5}, [1, 2, 3], {"learner": "tree"}) == 1
    assert store.save_model("m", H1, blob + b"x", {"rmse": 0.4}, [4], {}) == 2
    latest = store.latest_model("m")
    assert latest is not None and latest.version == 2 and latest.blob == blob + b"x" and latest.metrics == {"rmse": 0.4}
    first = store.model("m", 1)
    assert first.blob == blob and first.trained_on == (1, 2, 3) and first.meta == {"learner": "tree"}
    assert [m.version for m in store.models("m")] == [2, 1]
    with pytest.raises(StoreError, match="never pickle"):
        store.save_model("m", H1, b"\x80\x04\x95pickle", {}, [], {})
    with pytest.raises(StoreError, match="no model"):
        store.model("m", 9)


def test_evaluations(store: ExperienceStore) -> None:
    run_id, _, _ = _write(store)
    eid = store.save_evaluation("fig7", run_id, [{"fn": "learned", "t": 1.5}, {"fn": "programmed", "t": 2.0}])
    [ev] = store.evaluations("fig7")
    assert ev.id == eid and ev.run_id == run_id and ev.rows[1] == {"fn": "programmed", "t": 2.0}
    assert ev.meta == {}
    store.save_evaluation("fig7b", run_id, [], {"models": {"learned": {"problem": "nav", "version": 3}}})
    assert store.evaluations("fig7b")[0].meta["models"]["learned"]["version"] == 3
    assert store.evaluations("none") == []


def _counts(store: ExperienceStore) -> tuple[int, int]:
    with store.engine.connect() as c:
        n_exp = c.execute(sa.text("SELECT count(*) FROM experiences")).scalar_one()
        n_data = c.execute(sa.text("SELECT count(*) FROM data_values")).scalar_one()
    return int(n_exp), int(n_data)


def test_prune_keep_last_removes_children_and_data(store: ExperienceStore) -> None:
    for _ in range(3):
        _write(store, n_places=2, grips_per_place=2)
    assert _counts(store) == (18, 3 * (2 * 8 + 4 * 5))
    keep = [e.id for e in store.experiences("place")][-2:]
    assert store.prune(keep_last=2) == 12  # 4 roots with 2 grips each
    assert [e.id for e in store.experiences("place")] == keep
    assert _counts(store) == (6, 2 * 8 + 4 * 5)
    assert len(store.experiences("place/grip")) == 4
    # by automaton: grips only, parents stay
    assert store.prune(keep_last=1, automaton="place/grip") == 3
    assert len(store.experiences("place")) == 2 and len(store.experiences("place/grip")) == 1
    assert store.stats().runs == 3  # runs and their task trees stay


def test_prune_older_than(store: ExperienceStore) -> None:
    _write(store)  # collected 2026-01-02
    sid = store.register_spec("experience", "kitchen", H1, "x")
    run_id = store.begin_run(factory.info(), datetime.now(UTC))
    store.finish_run(run_id, factory.summary(), factory.tree(H1, n_places=1), {H1: sid}, datetime.now(UTC))
    assert store.prune(older_than=timedelta(days=1)) == 6
    assert [e.run_id for e in store.experiences("place")] == [run_id]
    assert store.prune(older_than=timedelta(days=1), keep_last=0) == 0
    with pytest.raises(StoreError, match="older_than and/or keep_last"):
        store.prune()


def test_prune_is_atomic(store: ExperienceStore) -> None:
    """A prune that fails half-way leaves everything in place."""
    for _ in range(2):
        _write(store)
    before = _counts(store)
    calls = {"n": 0}

    def boom(conn, cursor, statement, *args):  # type: ignore[no-untyped-def]
        if statement.lstrip().upper().startswith("DELETE FROM EXPERIENCES"):
            calls["n"] += 1
            raise RuntimeError("disk on fire")

    sa.event.listen(store.engine, "before_cursor_execute", boom)
    try:
        with pytest.raises(RuntimeError, match="disk on fire"):
            store.prune(keep_last=0)
    finally:
        sa.event.remove(store.engine, "before_cursor_execute", boom)
    assert calls["n"] == 1
    assert _counts(store) == before  # the data deletes before it were rolled back
    assert store.prune(keep_last=0) == before[0]
    assert _counts(store) == (0, 0)


def test_stats(store: ExperienceStore) -> None:
    _write(store)
    store.begin_run(factory.info(), datetime.now(UTC))
    st = store.stats()
    assert (st.runs, st.runs_incomplete, st.experiences, st.specs) == (2, 1, 6, 1)
    assert st.by_automaton == {"place": 2, "place/grip": 4} and st.revision == store.revision()
    assert st.data_values == 2 * 8 + 4 * 5 and st.backend == store.backend


def test_large_batches_cross_chunk_limits(store: ExperienceStore) -> None:
    """More ids than one IN list holds, through finish_run, experiences and prune."""
    sid = store.register_spec("experience", "kitchen", H1, "x")
    run_id = store.begin_run(factory.info(), datetime.now(UTC))
    exps = [Experience(i, "tick", H1, None, i, None, float(i), i + 0.5, TaskStatus.SUCCEEDED,
                       data=(Datum("i", DataEvent.END, i + 0.5, float(i)),)) for i in range(1, 1301)]
    ids = store.finish_run(run_id, factory.summary(), exps, {H1: sid})
    assert len(set(ids)) == 1300
    got = store.experiences("tick")
    assert [g.value("i") for g in got] == [float(i) for i in range(1, 1301)]
    assert store.prune(keep_last=100) == 1200 and len(store.flatten("tick")[1]) == 100


def test_constraint_violation_is_a_store_error_and_writes_nothing(store: ExperienceStore) -> None:
    sid = store.register_spec("experience", "kitchen", H1, "x")
    run_id = store.begin_run(factory.info(), datetime.now(UTC))
    tasks = factory.task_tree()
    with pytest.raises(StoreError, match="constraint.*nothing was written"):
        store.finish_run(run_id, factory.summary(tasks=(*tasks, tasks[0])), factory.tree(H1), {H1: sid})
    assert store.run(run_id).incomplete and store.tasks(run_id) == [] and store.stats().experiences == 0


def test_sqlite_writes_take_the_write_lock_at_once(tmp_path) -> None:  # type: ignore[no-untyped-def]
    seen: list[str] = []
    with open_store(str(tmp_path / "r.db")) as s:
        sa.event.listen(s.engine, "before_cursor_execute",
                        lambda conn, cur, stmt, *a: seen.append(stmt.split()[0] + " " + (stmt.split() + [""])[1]))
        s.begin_run(factory.info(), datetime.now(UTC))
        s.runs()
    assert seen[0] == "BEGIN IMMEDIATE" and "BEGIN " in seen  # the read is a plain BEGIN
