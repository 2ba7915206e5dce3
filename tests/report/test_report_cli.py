"""``roll report`` from the command line: what it writes, what it refuses, --force, --json,
and that strangers' names are escaped. No browser here (tests/report/test_report_pages.py
opens the pages)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app

ROOT = Path(__file__).resolve().parents[2]
PLAN = ROOT / "plans" / "random_navigation.yaml"
HOSTILE = '<script>alert("x")</script><img src=x onerror=alert(1)>'


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Two real runs, and a synthetic one whose plan, world and task names are HTML."""
    from roll_cli.core.enums import RunStatus, TaskKind, TaskStatus
    from roll_cli.core.records import RunInfo, RunSummary, TaskRecord
    from roll_cli.stages.run import run
    from roll_cli.store import open_store

    url = str(tmp_path_factory.mktemp("report-cli") / "store.db")
    run(PLAN, url, args={"n": 1}, seed=0)
    run(PLAN, url, args={"n": 1}, seed=1)
    info = RunInfo(plan=HOSTILE, plan_file=None, world=HOSTILE, seed=9, command="run")
    task = TaskRecord(id=1, parent_id=None, path="/" + HOSTILE, kind=TaskKind.PLAN, name=HOSTILE, label=HOSTILE,
                      args={}, status=TaskStatus.FAILED, failure_class=HOSTILE, failure_message=HOSTILE,
                      t_begin=0.0, t_end=1.0)
    with open_store(url) as st:
        rid = st.begin_run(info)
        st.finish_run(rid, RunSummary(info=info, status=RunStatus.FAILED, sim_time=1.0, ticks=10, tasks=(task,),
                                      result={"note": HOSTILE}, failure_class=HOSTILE, failure_message=HOSTILE,
                                      listener_errors=(HOSTILE,)), [])
    return url


def _roll(*args: str) -> Any:
    return CliRunner().invoke(app, list(args), catch_exceptions=False)


def _digest(d: Path) -> dict[str, str]:
    return {str(p.relative_to(d)): hashlib.md5(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*")) if p.is_file()}


def test_writes_a_report_and_json(store: str, tmp_path: Path) -> None:
    before = hashlib.md5(Path(store).read_bytes()).hexdigest()
    out = tmp_path / "new" / "rep"
    res = _roll("report", "--store", store, "--out", str(out), "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["index"] == str(out / "index.html") and doc["counts"]["runs"] == 3
    assert {"overview", "runs", "automata"} <= set(doc["pages"])
    manifest = json.loads((out / ".roll-report.json").read_text())
    on_disk = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} - {".roll-report.json", ".roll-report.lock"}
    assert set(manifest["files"]) == on_disk
    assert doc["files"] == len(on_disk) + 1
    assert {"index.html", "runs.html", "automata.html", "assets/plotly.min.js", "assets/report.css"} <= on_disk
    assert not any(p.name.startswith(".roll-report-staging") for p in out.iterdir())
    # the store is only read
    assert hashlib.md5(Path(store).read_bytes()).hexdigest() == before
    assert not Path(store + "-journal").exists()
    # self-contained: no URL that leaves the report
    for page in out.rglob("*.html"):
        text = page.read_text()
        assert "http://" not in text.replace("http://www.w3.org", "") and "https://" not in text, page
        assert "cdn" not in text.lower(), page


def test_names_from_the_store_are_escaped(store: str, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    assert _roll("report", "--store", store, "--out", str(out)).exit_code == 0
    page = (out / "runs" / "3.html").read_text()
    assert HOSTILE not in page and "<script>alert" not in page
    assert "&lt;script&gt;alert(" in page
    for name in ("index.html", "runs.html"):
        assert "<script>alert" not in (out / name).read_text()
    # in the chart's JSON, "<" is never raw: the name cannot close the script element
    assert "\\u003cscript\\u003ealert" in page


def test_refuses_an_existing_report_without_force(store: str, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    assert _roll("report", "--store", store, "--out", str(out)).exit_code == 0
    before = _digest(out)
    res = _roll("report", "--store", store, "--out", str(out))
    assert res.exit_code == 2
    assert res.stderr.strip().count("\n") == 0 and "give --force" in res.stderr
    assert _digest(out) == before
    res = _roll("report", "--store", store, "--out", str(out), "--json")
    assert res.exit_code == 2 and "refusing" in json.loads(res.stdout)["error"]["message"]


def test_refuses_a_directory_that_is_not_a_report_even_with_force(store: str, tmp_path: Path) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    for extra in ((), ("--force",)):
        res = _roll("report", "--store", store, "--out", str(out), *extra)
        assert res.exit_code == 2 and "not a roll report" in res.stderr
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    f = tmp_path / "file"
    f.write_text("x")
    res = _roll("report", "--store", store, "--out", str(f), "--force")
    assert res.exit_code == 2 and "not a directory" in res.stderr and f.read_text() == "x"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _roll("report", "--store", store, "--out", str(empty)).exit_code == 0


def test_force_replaces_only_its_own_files(store: str, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    assert _roll("report", "--store", store, "--out", str(out), "--runs", "1").exit_code == 0
    assert sorted(p.name for p in (out / "runs").glob("*.html")) == ["3.html"]
    (out / "mine.txt").write_text("mine")  # a user's file in the report: never touched
    (out / "runs" / "1.html").write_text("my own page")  # in the way of a page the next report writes
    before = _digest(out)
    res = _roll("report", "--store", store, "--out", str(out), "--force", "--json")
    assert res.exit_code == 2, res.output
    assert "roll report did not write it" in json.loads(res.stdout)["error"]["message"]
    assert _digest(out) == before  # the refusal wrote nothing
    (out / "runs" / "1.html").unlink()
    index_before = (out / "index.html").stat().st_ino
    res = _roll("report", "--store", store, "--out", str(out), "--force", "--json")
    assert res.exit_code == 0, res.output
    assert (out / "index.html").stat().st_ino != index_before  # replaced (a new file renamed into place)
    assert (out / "mine.txt").read_text() == "mine"
    assert sorted(p.name for p in (out / "runs").glob("*.html")) == ["1.html", "2.html", "3.html"]
    # a smaller report removes the pages of the previous one it no longer has, nothing else
    res = _roll("report", "--store", store, "--out", str(out), "--force", "--runs", "1", "--json")
    assert res.exit_code == 0
    from roll_cli.report.context import slug

    # run 3's world cannot be drawn, so the kitchen's map (drawn once, under runs 1 and 2) goes too
    assert sorted(json.loads(res.stdout)["removed"]) == sorted(["runs/1.html", "runs/2.html",
                                                                f"assets/map-{slug('kitchen', 'w')}.png"])
    assert sorted(p.name for p in (out / "runs").glob("*.html")) == ["3.html"]
    assert (out / "mine.txt").read_text() == "mine"
    assert "mine.txt" not in json.loads((out / ".roll-report.json").read_text())["files"]


def test_a_failing_page_leaves_nothing(store: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from roll_cli.report.pages import automata

    def boom(_ctx: Any) -> list[Path]:
        raise RuntimeError("page failed")

    monkeypatch.setattr(automata.PAGE, "write", boom)
    out = tmp_path / "a" / "rep"
    with pytest.raises(RuntimeError, match="page failed"):
        _roll("report", "--store", store, "--out", str(out))
    assert not (tmp_path / "a").exists()  # the directories it made are gone again
    old = tmp_path / "old"
    monkeypatch.undo()
    assert _roll("report", "--store", store, "--out", str(old)).exit_code == 0
    before = _digest(old)
    monkeypatch.setattr(automata.PAGE, "write", boom)
    with pytest.raises(RuntimeError):
        _roll("report", "--store", store, "--out", str(old), "--force")
    assert _digest(old) == before and not any(p.name.startswith(".roll-report-staging") for p in old.iterdir())


def test_bad_input_is_one_line(store: str, tmp_path: Path) -> None:
    res = _roll("report", "--store", str(tmp_path / "missing.db"), "--out", str(tmp_path / "r"), "--json")
    assert res.exit_code == 2 and "error" in json.loads(res.stdout)
    assert not (tmp_path / "r").exists()
    res = _roll("report", "--store", store, "--out", str(tmp_path / "r"), "--figure7", str(tmp_path / "nope"))
    assert res.exit_code == 2 and "--figure7" in res.stderr and res.stderr.count("\n") == 1
    assert not (tmp_path / "r").exists()
    res = _roll("report", "--store", store, "--out", str(Path(store).parent))
    assert res.exit_code == 2  # the store's own directory is not an empty one


@pytest.mark.postgres
def test_a_postgresql_store(pg_url: str, tmp_path: Path) -> None:
    """The bulk reads are plain SQL: the same report from a PostgreSQL store."""
    from roll_cli.stages.run import run

    run(PLAN, pg_url, args={"n": 2}, seed=0)
    out = tmp_path / "rep"
    res = _roll("report", "--store", pg_url, "--out", str(out), "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["counts"]["runs"] == 1
    page = (out / "runs" / "1.html").read_text()
    assert 'data-name="tasks"' in page and '"name":"tasks"' in page and "robot-path" in page


def test_a_run_page_names_the_learned_models_its_plan_called(tmp_path: Path) -> None:
    """runs.models (the model version each learned function used, revision 0008) is on the run's page."""
    import re

    from roll_cli.core.enums import RunStatus
    from roll_cli.core.records import RunInfo, RunSummary
    from roll_cli.store import open_store

    url = str(tmp_path / "roll.db")
    info = RunInfo(plan="timed-tour", plan_file=None, world="kitchen", seed=4, command="run")
    models = [{"function": "navigation_time", "model": "navigation_time", "version": 3, "chosen": "pinned",
               "calls": 7}, {"function": "grip_time", "model": "grip_time", "version": 12, "chosen": "newest",
                             "calls": 2}]
    with open_store(url) as st:
        rid = st.begin_run(info)
        st.finish_run(rid, RunSummary(info=info, status=RunStatus.SUCCEEDED, sim_time=2.0, ticks=20, tasks=(),
                                      models=tuple(models)), [])
        stored = st.run_models(rid)
    assert stored == models
    out = tmp_path / "rep"
    assert _roll("report", "--store", url, "--out", str(out)).exit_code == 0
    page = (out / "runs" / f"{rid}.html").read_text()
    table = page[page.index('data-roll="run-models"'):]
    table = table[:table.index("</table>")]
    rows = re.findall(r"<tr><td>(.*?)</td><td>(.*?)</td><td data-value=\"(\d+)\">(?:.*?)</td><td>(.*?)</td>", table)
    assert [(f, m, int(v), c) for f, m, v, c in rows] == [(x["function"], x["model"], x["version"], x["chosen"])
                                                          for x in models]


_SLOW_WRITER = """
import sys, time
from pathlib import Path
from roll_cli.report.pages import overview
from roll_cli.stages.report import write_store_report

write = overview.PAGE.write


def slow(ctx):
    Path(sys.argv[3]).write_text("writing")
    deadline = time.monotonic() + 120
    while not Path(sys.argv[4]).exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    return write(ctx)


overview.PAGE.write = slow
res = write_store_report(sys.argv[1], sys.argv[2])
print(len(res.files))
"""


def test_a_second_concurrent_report_into_the_same_directory_refuses_and_the_first_completes(
        store: str, tmp_path: Path) -> None:
    """F4: two processes. The first is held in the middle of its write (its staging directory exists); a second
    ``roll report`` into the same directory refuses with one line, exit 2, and touches nothing; the first then
    completes a whole report. A staging directory no report holds is removed by the next report."""
    import os
    import subprocess
    import sys
    import time

    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "300"}
    out = tmp_path / "rep"
    started, go = tmp_path / "started", tmp_path / "go"
    first = subprocess.Popen([sys.executable, "-c", _SLOW_WRITER, store, str(out), str(started), str(go)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        for _ in range(1200):
            if started.exists() or first.poll() is not None:
                break
            time.sleep(0.05)
        assert started.exists(), first.communicate()[1]
        staging = [p for p in out.iterdir() if p.name.startswith(".roll-report-staging-")]
        assert len(staging) == 1
        before = _digest(out)
        for force in ((), ("--force",)):
            second = subprocess.run([sys.executable, "-m", "roll_cli", "report", "--store", store, "--out", str(out),
                                     *force], capture_output=True, text=True, env=env, check=False)
            assert second.returncode == 2, second.stderr
            assert second.stderr.strip().splitlines() == [f"error: another roll report is writing {out}"]
            assert staging[0].is_dir() and _digest(out) == before  # the first report's files are untouched
        go.write_text("go")
        stdout, stderr = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, stderr
    manifest = json.loads((out / ".roll-report.json").read_text())
    assert int(stdout.strip()) == len(manifest["files"]) + 1 and (out / "index.html").is_file()
    assert all((out / f).is_file() for f in manifest["files"])
    assert not [p for p in out.iterdir() if p.name.startswith(".roll-report-staging-")]
    # a staging directory a killed report left (its lock is free) is removed by the next report
    left = out / ".roll-report-staging-killed"
    left.mkdir()
    (left / ".roll-staging").write_text("roll report staging directory\n")
    assert _roll("report", "--store", store, "--out", str(out), "--force").exit_code == 0
    assert not left.exists()
