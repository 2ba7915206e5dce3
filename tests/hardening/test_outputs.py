"""Output files never destroy a user's data (issue 12, defects 1 and 10).

Every command that writes a file refuses the store, its side files and anything that
resolves to them (even with ``--force``), refuses an existing file without ``--force``,
and writes through a temporary file renamed into place. ``roll store show`` is bounded by
default, and ``--all --json`` streams valid JSON.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

import pytest

from roll_cli.core.enums import DataEvent, RunStatus, TaskStatus
from roll_cli.core.records import Datum, Experience, RunInfo, RunSummary
from roll_cli.store import open_store
from tests.hardening.helpers import assert_user_error, counts, invoke, make_project


def md5(p: Path) -> str:
    return hashlib.md5(p.read_bytes()).hexdigest()  # noqa: S324 - a checksum, not security


def _store(tmp_path: Path, n_exp: int = 6, n_vals: int = 4, interval: int = 0) -> Path:
    """A SQLite store with one run of ``n_exp`` activations of automaton ``nav``."""
    db = tmp_path / "s.db"
    with open_store(str(db)) as store:
        sid = store.register_spec("experience", "nav", "h" * 64, "automata: []")
        info = RunInfo("p", None, "toy", 0)
        run_id = store.begin_run(info, datetime.now(UTC))
        exps = [Experience(key=k + 1, automaton="nav", spec_hash="h" * 64, parent_key=None, occurrence=k,
                           task_id=None, t_begin=float(k), t_end=k + 1.0, outcome=TaskStatus.SUCCEEDED,
                           data=tuple(Datum(f"v{j}", DataEvent.END, float(k), k + j) for j in range(n_vals))
                           + tuple(Datum("x", DataEvent.INTERVAL, k + i / 10, float(i), seq=i)
                                   for i in range(interval)))
                for k in range(n_exp)]
        store.finish_run(run_id, RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=1.0, ticks=1, tasks=()),
                         exps, {"h" * 64: sid}, datetime.now(UTC))
    with sqlite3.connect(db) as c:  # fold the WAL in, so that md5 of the main file says everything
        c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    return db


def _export(db: Path, out: Path | str, *extra: str) -> tuple[int, str]:
    res = invoke(["store", "export", "-a", "nav", "--store", str(db), "--out", str(out), *extra])
    return res.exit_code, res.output


@pytest.mark.parametrize("force", [False, True])
def test_export_onto_its_own_store_is_refused(tmp_path: Path, force: bool) -> None:
    db = _store(tmp_path)
    before, rows = md5(db), counts(db)
    link = tmp_path / "link.db"
    link.symlink_to(db)
    hard = tmp_path / "hard.db"
    os.link(db, hard)
    extra = ("--force",) if force else ()
    for target in (db, link, hard, Path(f"{db}-wal"), Path(f"{db}-shm"), tmp_path / "." / "s.db"):
        code, out = _export(db, target, *extra)
        msg = assert_user_error(type("O", (), {"exit_code": code, "output": out})())
        assert "store" in msg, msg
        assert md5(db) == before and counts(db) == rows
    assert not list(tmp_path.glob(".*.tmp*")), "a temporary file was left behind"


def test_export_refuses_an_existing_file_without_force(tmp_path: Path) -> None:
    db = _store(tmp_path)
    out = tmp_path / "mine.csv"
    out.write_text("precious\n")
    code, output = _export(db, out)
    assert code == 2 and "--force" in output and str(out) in output, output
    assert out.read_text() == "precious\n"
    code, output = _export(db, out, "--force")
    assert code == 0, output
    assert out.read_text().startswith("id,run_id,")
    assert len(out.read_text().splitlines()) == 7


@pytest.mark.timeout(30)  # the old code blocked for ever opening the FIFO
@pytest.mark.parametrize("force", [False, True])
@pytest.mark.parametrize("kind", ["dir", "fifo", "dangling"])
def test_export_refuses_a_target_that_is_no_regular_file(tmp_path: Path, kind: str, force: bool) -> None:
    db = _store(tmp_path)
    target = tmp_path / "t"
    if kind == "dir":
        target.mkdir()
    elif kind == "fifo":
        os.mkfifo(target)
    else:
        target.symlink_to(tmp_path / "nowhere")
    code, output = _export(db, target, *(("--force",) if force else ()))
    assert code == 2 and "refusing to write" in output, output
    assert not (tmp_path / "nowhere").exists()


def test_a_failed_export_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A write that fails part-way (here: the disk fills after the first rows) leaves the
    file as it was: the rows went to a temporary file, which is removed."""
    from roll_cli.stages import store_admin

    db = _store(tmp_path, n_exp=50)
    out = tmp_path / "old.csv"
    out.write_text("the old export\n")
    real = store_admin._write_text

    def failing(buf, kind, cols, rows):  # type: ignore[no-untyped-def]
        def some() -> object:
            for i, r in enumerate(rows):
                if i == 10:
                    raise OSError(28, "No space left on device")
                yield r
        return real(buf, kind, cols, some())

    monkeypatch.setattr(store_admin, "_write_text", failing)
    code, output = _export(db, out, "--force")
    assert code == 2 and "No space left" in output, output
    assert out.read_text() == "the old export\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv", "s.db"]


@pytest.mark.parametrize("force", [False, True])
def test_every_out_command_refuses_the_store(tmp_path: Path, force: bool) -> None:
    """world show and model never write over the store, even with --force."""
    db = _store(tmp_path)
    before = md5(db)
    f = ["--force"] if force else []
    for args in (["world", "show", "--out", str(db), *f, "--store", str(db)],
                 ["model", "--automaton", "nav", "--out", str(db), *f, "--store", str(db)],
                 ["model", "--automaton", "nav", "--out", str(tmp_path / "s.json"), *f, "--store",
                  str(tmp_path / "s.json")]):
        res = invoke(args)
        msg = assert_user_error(res)
        assert "store" in msg, (args, msg)
        assert md5(db) == before
    # a model's .mmd beside its JSON is checked too: s.mmd -> the store under another name
    (tmp_path / "m.mmd").symlink_to(db)
    res = invoke(["model", "--automaton", "nav", "--out", str(tmp_path / "m.json"), "--force", "--store", str(db)])
    assert res.exit_code == 2 and "store" in res.output, res.output
    assert md5(db) == before and not (tmp_path / "m.json").exists()


def test_world_show_refuses_an_existing_file_and_keeps_it(tmp_path: Path) -> None:
    out = tmp_path / "map.png"
    out.write_bytes(b"mine")
    res = invoke(["world", "show", "--out", str(out)])
    assert res.exit_code == 2 and "--force" in res.output
    assert out.read_bytes() == b"mine"


def test_figure7_refuses_existing_results(tmp_path: Path) -> None:
    out = tmp_path / "f7"
    out.mkdir()
    (out / "report.md").write_text("my notes\n")
    res = invoke(["experiment", "figure7", "--seeds", "1", "--iterations", "1", "--out", str(out)])
    assert res.exit_code == 2 and "report.md" in res.output and "--force" in res.output, res.output
    assert (out / "report.md").read_text() == "my notes\n"
    assert sorted(p.name for p in out.iterdir()) == ["report.md"]
    (out / "report.md").unlink()
    (out / "stores").mkdir()
    (out / "stores" / "seed-1.db").write_text("not a store\n")
    res = invoke(["experiment", "figure7", "--seeds", "1", "--iterations", "1", "--out", str(out), "--force"])
    assert res.exit_code == 2 and "not a roll store" in res.output, res.output
    assert (out / "stores" / "seed-1.db").read_text() == "not a store\n"


# -- defect 10: bounded show, streamed --json and export -------------------------------


def test_show_is_bounded_by_default(tmp_path: Path) -> None:
    db = _store(tmp_path, n_exp=1, n_vals=2, interval=20_000)
    res = invoke(["store", "show", "exp:1", "--store", str(db)])
    assert res.exit_code == 0, res.output
    assert "19902 more values" in res.output, res.output[-500:]
    assert len(res.output.splitlines()) < 200
    res = invoke(["store", "show", "exp:1", "--store", str(db), "--json", "--limit", "5"])
    doc = json.loads(res.output)["experience"]
    assert len(doc["data"]) == 5 and doc["data_omitted"] == 20_002 - 5


def test_show_all_json_streams_every_value_as_strict_json(tmp_path: Path) -> None:
    db = _store(tmp_path, n_exp=1, n_vals=3, interval=5_000)
    res = invoke(["store", "show", "exp:1", "--store", str(db), "--json", "--all"])
    assert res.exit_code == 0, res.output[-300:]
    doc = json.loads(res.output, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    with open_store(str(db), create=False) as s:
        full = s.experience(1).to_json()
    assert doc == {"experience": full}
    assert len(doc["experience"]["data"]) == 5_003


def test_show_all_json_of_a_tree(tmp_path: Path) -> None:
    """Nested activations stream into the same document as the bounded read."""
    db = tmp_path / "t.db"
    with open_store(str(db)) as store:
        sid = store.register_spec("experience", "t", "t" * 64, "automata: []")
        info = RunInfo("p", None, "toy", 0)
        rid = store.begin_run(info, datetime.now(UTC))

        def e(key: int, parent: int | None, name: str, n: int) -> Experience:
            return Experience(key=key, automaton=name, spec_hash="t" * 64, parent_key=parent, occurrence=0,
                              task_id=None, t_begin=0.0, t_end=1.0, outcome=TaskStatus.SUCCEEDED,
                              data=tuple(Datum(f"d{i}", DataEvent.END, 1.0, i) for i in range(n)))
        exps = [e(1, None, "a", 2), e(2, 1, "a/b", 0), e(3, 1, "a/c", 3), e(4, 3, "a/c/d", 1)]
        store.finish_run(rid, RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=1.0, ticks=1, tasks=()),
                         exps, {"t" * 64: sid}, datetime.now(UTC))
        root = min(x.id for x in store.experiences("a"))
        full = store.experience(root).to_json()
    res = invoke(["store", "show", f"exp:{root}", "--store", str(db), "--json", "--all"])
    assert json.loads(res.output) == {"experience": full}
    res = invoke(["store", "show", f"exp:{root}", "--store", str(db), "--json", "--limit", "1"])
    bounded = json.loads(res.output)["experience"]
    assert bounded["children_omitted"] == 1 and bounded["data_omitted"] == 1
    assert len(bounded["children"]) == 1


def test_run_show_bounds_its_task_tree(tmp_path: Path) -> None:
    proj = make_project(tmp_path)
    res = invoke(["run", str(proj.plan), "--world", "toy", "--store", str(proj.db), "--args", "{n: 30}"])
    assert res.exit_code == 0, res.output
    res = invoke(["store", "show", "1", "--store", str(proj.db), "--limit", "10"])
    assert res.exit_code == 0 and "more tasks" in res.output, res.output
    doc = json.loads(invoke(["store", "show", "1", "--store", str(proj.db), "--limit", "10", "--json"]).output)
    assert len(doc["tasks"]) == 10 and doc["tasks_omitted"] > 50


def test_export_streams_the_same_rows_as_flatten(tmp_path: Path) -> None:
    """Batches of activations give exactly the rows and columns of one read."""
    from roll_cli.stages import store_admin

    db = _store(tmp_path, n_exp=1234, n_vals=3, interval=3)
    with open_store(str(db), create=False) as s:
        cols, rows = s.flatten("nav")
        cols2, it = s.iter_flat("nav", batch=100)
        assert cols2 == cols and list(it) == rows
    out = tmp_path / "e.jsonl"
    res = store_admin.export(str(db), "nav", "jsonl", out)
    assert res["rows"] == 1234
    lines = out.read_text().splitlines()
    assert len(lines) == 1234 and json.loads(lines[-1])["x@interval"] == [0.0, 1.0, 2.0]
