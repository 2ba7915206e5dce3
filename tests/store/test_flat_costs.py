"""Issue 18, the store side: costs that stay flat as a store ages.

- the newest model version of a code hash is one index lookup, and a change token says
  cheaply whether anything may have changed (exact hot-swap: a model stored by another
  process is seen at the next ask);
- migration 0005 backfills ``models.code_hash`` and keeps the metadata apart from the blob
  (SQLite: the blob is the row's last column), without loss;
- abstract rows are counted by ``COUNT(*)``;
- retention: old model versions (``--models-keep``), old runs' task trees
  (``--drop-task-trees``), and ``store runs`` bounded by default.

Every store test runs on a real SQLite file and a real PostgreSQL schema (``store_url``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
import sqlalchemy as sa

from roll_cli.core.errors import StoreError
from roll_cli.store import ExperienceStore, migrate, open_store
from tests.store import factory
from tests.store.cli import roll_store as _roll
from tests.store.test_migrations import _engine_at, _fill_0001

BLOB = b"PK\x03\x04" + b"z" * 5000
H = "e" * 64
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def store(store_url: str):  # type: ignore[no-untyped-def]
    s = open_store(store_url)
    yield s
    s.close()


def _save(s: ExperienceStore, name: str, code: str | None, blob: bytes = BLOB) -> int:
    meta = {"learner": "tree"} if code is None else {"learner": "tree", "code_hash": code}
    return s.save_model(name, "spec", blob, {"rmse": 0.1}, [1], meta)


def _scan(s: ExperienceStore, name: str, code: str) -> int | None:
    """The old answer: the newest version whose meta names the code hash."""
    return next((v for v, m in s.model_versions(name) if m.get("code_hash") == code), None)


# -- latest_model_version ----------------------------------------------------------------


def test_latest_model_version_is_the_newest_of_its_code_hash(store: ExperienceStore) -> None:
    assert store.latest_model_version("m", "c1") is None
    for code in ("c1", "c2", "c1", None, "c2", "c2"):
        _save(store, "m", code)
    _save(store, "other", "c1")
    assert store.latest_model_version("m", "c1") == 3 == _scan(store, "m", "c1")
    assert store.latest_model_version("m", "c2") == 6 == _scan(store, "m", "c2")
    assert store.latest_model_version("m", "c3") is None and store.latest_model_version("nope", "c1") is None
    assert store.latest_model_version("other", "c1") == 1
    # the old API still answers as before
    assert [v for v, _m in store.model_versions("m")] == [6, 5, 4, 3, 2, 1]
    assert store.model("m", 3).blob == BLOB and store.latest_model("m").version == 6  # type: ignore[union-attr]
    assert [m.version for m in store.models("m")] == [6, 5, 4, 3, 2, 1]


def test_latest_model_version_reads_only_the_index(tmp_path: Path) -> None:
    """SQLite answers from the covering index: the table (and so the blob) is never read."""
    with open_store(str(tmp_path / "s.db")) as s:
        _save(s, "m", "c1")
        with s.engine.connect() as c:
            plan = " ".join(str(r[-1]) for r in c.exec_driver_sql(
                "EXPLAIN QUERY PLAN SELECT max(version) FROM models WHERE name = 'm' AND code_hash = 'c1'"))
    assert "COVERING INDEX ix_models_name_code_version" in plan, plan


# -- change_token ------------------------------------------------------------------------


def test_change_token_moves_with_every_model_save(store: ExperienceStore, store_url: str) -> None:
    t0 = store.change_token()
    assert store.change_token() == t0  # nothing happened
    _save(store, "m", "c1")  # this store's own save
    t1 = store.change_token()
    assert t1 != t0 and store.change_token() == t1
    with open_store(store_url) as other:  # another store object, another pool
        _save(other, "m", "c1")
    t2 = store.change_token()
    assert t2 != t1 and store.latest_model_version("m", "c1") == 2


def test_change_token_sees_another_process_at_once(store: ExperienceStore, store_url: str) -> None:
    """Hot-swap is exact: once ``roll learn``'s process has stored a model, the very next
    ask of a running plan's store sees a new token (and then the new version)."""
    _save(store, "m", "c1")
    before = store.change_token()
    code = ("import sys\nfrom roll_cli.store import open_store\n"
            "with open_store(sys.argv[1]) as s:\n"
            "    s.save_model('m', 'spec', b'PK\\x03\\x04' + b'q' * 100, {}, [], {'code_hash': 'c1'})\n")
    subprocess.run([sys.executable, "-c", code, store_url], check=True, cwd=ROOT, timeout=120)
    assert store.change_token() != before
    assert store.latest_model_version("m", "c1") == 2


def test_change_token_of_a_read_open_and_after_close(tmp_path: Path) -> None:
    db = str(tmp_path / "s.db")
    with open_store(db) as w:
        _save(w, "m", "c1")
        with open_store(db, readonly=True) as r:
            t = r.change_token()
            _save(w, "m", "c1")
            assert r.change_token() != t and r.latest_model_version("m", "c1") == 2
    # close() released the probe connection: nothing is left open (the WAL side files go)
    assert not Path(db + "-wal").exists() or Path(db + "-wal").stat().st_size == 0


# -- abstract rows -----------------------------------------------------------------------


def test_count_abstract_rows(store: ExperienceStore) -> None:
    assert store.count_abstract_rows("nav", "v1") == 0
    store.write_abstract_rows("nav", "v1", [(1, {"x": 1}), (1, {"x": 2}), (3, {"x": 3})])
    store.write_abstract_rows("nav", "v2", [(1, {"x": 1})])
    store.write_abstract_rows("nav", "v1", [(3, {"x": 9}), (4, {"x": 4})])  # source 3 is skipped
    assert store.count_abstract_rows("nav", "v1") == 4 == len(store.abstract_rows("nav", "v1"))
    assert store.count_abstract_rows("nav", "v2") == 1 and store.count_abstract_rows("other", "v1") == 0


# -- migration 0005 ----------------------------------------------------------------------


def test_upgrade_to_0005_backfills_code_hash_and_keeps_every_model(store_url: str) -> None:
    eng = _engine_at(store_url, "0001")
    _fill_0001(eng)
    migrate.upgrade(eng, "0004")
    with eng.begin() as c:
        for v, meta in ((2, {"code_hash": "c1", "n": 1}), (3, {"code_hash": "c2"}), (4, {"code_hash": "c1"}),
                        (5, {"code_hash": 7})):
            c.execute(sa.text("INSERT INTO models (name, version, spec_hash, blob, metrics, trained_on, meta, "
                              "created_at) VALUES ('m', :v, 'h0', :b, '{\"r\": 0.5}', '[1, 2]', :meta, :ts)"),
                      {"v": v, "b": BLOB + bytes([v]), "meta": json.dumps(meta), "ts": datetime(2026, 3, 4)})
    eng.dispose()
    with open_store(store_url, upgrade=True) as s:
        assert s.revision() == migrate.head_revision()
        assert s.latest_model_version("m", "c1") == 4 and s.latest_model_version("m", "c2") == 3
        assert s.latest_model_version("m", "7") is None  # not a hash: no column value
        assert [v for v, _m in s.model_versions("m")] == [5, 4, 3, 2, 1]
        m2 = s.model("m", 2)
        assert (m2.blob, m2.metrics, m2.trained_on, m2.meta) == (BLOB + b"\x02", {"r": 0.5}, (1, 2),
                                                                 {"code_hash": "c1", "n": 1})
        assert s.model("m", 1).blob == b"PK\x03\x04zz"
        assert s.run(1).tasks_dropped is None and len(s.tasks(1)) == 1
        assert _save(s, "m", "c1") == 6 and s.latest_model_version("m", "c1") == 6
        with s.engine.connect() as c:
            cols = [col["name"] for col in sa.inspect(c).get_columns("models")]
    if store_url.startswith("sqlite") or "://" not in store_url:
        assert cols[-1] == "blob", cols  # the metadata comes before the blob in every row


def test_model_row_order_is_reused_ids_free(tmp_path: Path) -> None:
    """The rebuilt models table keeps AUTOINCREMENT: a pruned newest id is never reused."""
    db = str(tmp_path / "s.db")
    eng = _engine_at(db, "0004")
    eng.dispose()
    with open_store(db, upgrade=True) as s, s.engine.connect() as c:
        sql = c.exec_driver_sql("SELECT sql FROM sqlite_master WHERE name = 'models'").scalar_one()
    assert "AUTOINCREMENT" in sql


# -- prune: model versions ---------------------------------------------------------------


def test_prune_models_keeps_newest_pinned_and_evaluated(store: ExperienceStore) -> None:
    for _ in range(6):
        _save(store, "m", "c1")
    for _ in range(3):
        _save(store, "n", "c1")
    store.save_evaluation("ev", None, [], {"models": {"m": {"problem": "m", "version": 2},
                                                      "n-old": {"problem": "n", "version": 1}}})
    store.save_evaluation("old", None, [])  # before 0003: no meta, names no model
    assert store.prune_models(2, dry_run=True) == [("m", 1), ("m", 3), ("m", 4)]
    assert [v for v, _ in store.model_versions("m")] == [6, 5, 4, 3, 2, 1]  # a dry run removes nothing
    assert store.prune_models(2) == [("m", 1), ("m", 3), ("m", 4)]
    assert [v for v, _ in store.model_versions("m")] == [6, 5, 2]
    assert [v for v, _ in store.model_versions("n")] == [3, 2, 1]
    assert store.prune_models(1, "n") == [("n", 2)] and [v for v, _ in store.model_versions("m")] == [6, 5, 2]
    assert _save(store, "m", "c1") == 7  # version numbers are never reused
    with pytest.raises(StoreError, match=">= 1"):
        store.prune_models(0)


def test_prune_models_command(store_url: str) -> None:
    with open_store(store_url) as s:
        for _ in range(4):
            _save(s, "m", "c1")
    code, out, _ = _roll("prune", "--store", store_url, "--models-keep", "2", "--json")
    assert code == 0 and json.loads(out) == {"models_removed": [{"name": "m", "version": 1},
                                                                {"name": "m", "version": 2}]}
    code, out, _ = _roll("prune", "--store", store_url, "--models-keep", "1", "--model", "m")
    assert code == 0 and "removed 1 model versions: m v3" in out
    code, _out, err = _roll("prune", "--store", store_url, "--models-keep", "1", "--model", "typo")
    assert code == 2 and "no model 'typo'" in err and "nothing removed" in err
    code, _out, err = _roll("prune", "--store", store_url, "--models-keep", "0")
    assert code == 2
    code, _out, err = _roll("prune", "--store", store_url)
    assert code == 2 and "--models-keep" in err
    with open_store(store_url) as s:
        assert [v for v, _ in s.model_versions("m")] == [4]


# -- prune: task trees -------------------------------------------------------------------


def _run(s: ExperienceStore, ended: datetime) -> int:
    sid = s.register_spec("experience", "kitchen", H, factory.SPEC_TEXT)
    rid = s.begin_run(factory.info(), ended - timedelta(minutes=1))
    s.finish_run(rid, factory.summary(), factory.tree(H), {H: sid}, ended)
    return rid


def test_drop_task_trees_keeps_runs_and_experiences(store: ExperienceStore) -> None:
    old = _run(store, datetime.now(UTC) - timedelta(days=40))
    new = _run(store, datetime.now(UTC))
    running = store.begin_run(factory.info(), datetime.now(UTC) - timedelta(days=50))
    before = store.experiences("place", H)
    assert store.drop_task_trees(timedelta(days=30), dry_run=True) == (1, 3) and store.task_count(old) == 3
    assert store.drop_task_trees(timedelta(days=30)) == (1, 3)
    assert store.task_count(old) == 0 and store.tasks(old) == [] and store.task_count(new) == 3
    assert store.run(old).tasks_dropped is not None and store.run(new).tasks_dropped is None
    assert store.run(running).tasks_dropped is None
    assert repr(store.experiences("place", H)) == repr(before)  # every experience (with its task_id) stays
    assert store.flatten("place", H)[1] and store.stats().tasks == 3
    assert store.drop_task_trees(timedelta(days=30)) == (0, 0)  # already dropped


def test_drop_task_trees_command_and_show(store_url: str) -> None:
    with open_store(store_url) as s:
        old = _run(s, datetime.now(UTC) - timedelta(days=40))
    code, _out, err = _roll("prune", "--store", store_url, "--drop-task-trees")
    assert code == 2 and "--older-than" in err
    code, _out, err = _roll("prune", "--store", store_url, "--drop-task-trees", "--older-than", "30d",
                            "--keep-last", "1")
    assert code == 2 and "separate call" in err
    code, out, _ = _roll("prune", "--store", store_url, "--drop-task-trees", "--older-than", "30d", "--json")
    assert code == 0 and json.loads(out) == {"task_trees_dropped": {"runs": 1, "tasks": 3}}
    code, out, _ = _roll("show", f"run:{old}", "--store", store_url)
    assert code == 0 and "task tree dropped" in out and "experiences place" in out
    code, out, _ = _roll("show", f"run:{old}", "--store", store_url, "--json")
    assert code == 0 and json.loads(out)["run"]["tasks_dropped"] and json.loads(out)["tasks"] == []


# -- store runs is bounded ---------------------------------------------------------------


def test_store_runs_shows_the_newest_50_by_default(tmp_path: Path) -> None:
    db = str(tmp_path / "s.db")
    with open_store(db) as s:
        for i in range(53):
            s.begin_run(factory.info(seed=i), datetime.now(UTC))
    code, out, _ = _roll("runs", "--store", db, "--json")
    assert code == 0 and [r["seed"] for r in json.loads(out)] == list(range(52, 2, -1))
    code, out, _ = _roll("runs", "--store", db)
    assert code == 0 and "newest 50 of 53" in out and "3 older runs" in out
    code, out, _ = _roll("runs", "--store", db, "--all", "--json")
    assert code == 0 and len(json.loads(out)) == 53
    code, out, _ = _roll("runs", "--store", db, "--limit", "2", "--json")
    assert code == 0 and [r["seed"] for r in json.loads(out)] == [52, 51]
    code, _out, err = _roll("runs", "--store", db, "--limit", "2", "--all")
    assert code == 2 and "not both" in err


# -- the display query left the repository -----------------------------------------------


def test_pose_names_and_track(store: ExperienceStore) -> None:
    from roll_cli.core.enums import DataEvent, TaskStatus
    from roll_cli.core.geometry import Pose
    from roll_cli.core.records import Datum, Experience

    sid = store.register_spec("experience", "k", H, factory.SPEC_TEXT)
    rid = store.begin_run(factory.info(), datetime.now(UTC))
    data = (Datum("robot-path", DataEvent.INTERVAL, 1.0, Pose(1.0, 2.0, 0.0, 0.0), 0),
            Datum("robot-path", DataEvent.INTERVAL, 2.0, Pose(1.0, 2.0, 0.0, 0.0), 1),
            Datum("robot-path", DataEvent.INTERVAL, 3.0, Pose(3.0, 2.0, 0.0, 0.0), 2),
            Datum("cup", DataEvent.END, 1.5, Pose(9.0, 9.0, 0.0, 0.0), 0))
    store.finish_run(rid, factory.summary(), [Experience(1, "path", H, None, 0, None, 0.0, 3.0,
                                                         TaskStatus.SUCCEEDED, None, data)], {H: sid})
    assert store.pose_names(rid) == ["cup", "robot-path"] and store.pose_names(rid, "robot") == ["robot-path"]
    assert store.pose_track(rid, ["robot-path"]) == [(1.0, 2.0), (3.0, 2.0)]
    assert store.pose_track(rid, ["robot-path", "cup"]) == [(1.0, 2.0), (9.0, 9.0), (1.0, 2.0), (3.0, 2.0)]
    assert not hasattr(store, "robot_path")  # the display's choice of datum left the repository
    assert store.pose_track(rid, []) == []


# -- exports stream in every format --------------------------------------------------------


def _big_store(db: str, n: int) -> None:
    from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
    from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary

    with open_store(db) as s:
        sid = s.register_spec("experience", "nav", H, "automata: []")
        info = RunInfo("p", None, "toy", 0)
        rid = s.begin_run(info, datetime.now(UTC))
        exps = [Experience(key=k + 1, automaton="nav", spec_hash=H, parent_key=None, occurrence=k, task_id=None,
                           t_begin=float(k), t_end=k + 1.0, outcome=TaskStatus.SUCCEEDED,
                           data=(Datum("v", DataEvent.END, float(k), float(k)),)) for k in range(n)]
        s.finish_run(rid, RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=1.0, ticks=1, tasks=()),
                     exps, {H: sid})
        s.write_abstract_rows("nav-a", "v1", [(k + 1, {"f": float(k)}) for k in range(n)])


@pytest.mark.parametrize("fmt", ["csv", "jsonl", "parquet", "abstraction"])
def test_export_writes_before_it_has_read_everything(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                     fmt: str) -> None:
    """The first rows are written while most rows are still unread, in every format."""
    pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    from roll_cli.stages import store_admin
    from roll_cli.store.reads import ExperienceReads

    n = 5000
    db = str(tmp_path / "s.db")
    _big_store(db, n)
    pulled = [0]
    at_first_write: list[int] = []

    def counting(rows):  # type: ignore[no-untyped-def]
        for r in rows:
            pulled[0] += 1
            yield r

    real_flat = ExperienceReads.iter_flat
    real_abs = ExperienceStore.iter_abstract_rows

    def iter_flat(self, *a, **kw):  # type: ignore[no-untyped-def]
        cols, rows = real_flat(self, *a, **kw)
        return cols, counting(rows)

    monkeypatch.setattr(ExperienceStore, "iter_flat", iter_flat)
    monkeypatch.setattr(ExperienceStore, "iter_abstract_rows",
                        lambda self, *a, **kw: counting(real_abs(self, *a, **kw)))
    real_table = pq.ParquetWriter.write_table
    monkeypatch.setattr(pq.ParquetWriter, "write_table",
                        lambda self, t, *a, **kw: (at_first_write.append(pulled[0]), real_table(self, t, *a, **kw)))

    class Out:
        def write(self, text: str) -> int:
            at_first_write.append(pulled[0])
            return len(text)

    if fmt == "parquet":
        res = store_admin.export(db, "nav", "parquet", tmp_path / "e.parquet")
    elif fmt == "abstraction":
        res = store_admin.export(db, None, "csv", None, stdout=Out(), abstraction="nav-a")  # type: ignore[arg-type]
        at_first_write[:] = [p - n for p in at_first_write]  # a first streamed pass finds the feature columns
    else:
        res = store_admin.export(db, "nav", fmt, None, stdout=Out())  # type: ignore[arg-type]
    assert res["rows"] == n
    first = [p for p in at_first_write if p > 0][0]
    assert first <= store_admin.PARQUET_GROUP + 1 < n, (fmt, first)
