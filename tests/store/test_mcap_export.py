"""``roll store export --run ID -f mcap``: real runs (kitchen, random navigation) in a real SQLite file and a
real PostgreSQL schema, exported, read back with the ``mcap`` reader and checked against the store's rows:
message counts and simulated timestamps per channel (tasks, activations, values, poses, fluents), the
schemas, and the refusals (unknown run, existing file, the store itself, wrong options)."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa

from roll_cli.store import open_store
from tests.store import factory
from tests.store.cli import roll_store

ROOT = Path(__file__).resolve().parents[2]
SPEC = str(ROOT / "specs" / "navigation_time.yaml")
PLAN = str(ROOT / "plans" / "random_navigation.yaml")
BUILTIN = ("record-all", "robot-path")


def _ns(t: float) -> int:
    return round(t * 1e9)


def _record(url: str) -> dict[str, int]:
    """A collected run (the navigation automaton, the robot-path trace) and a --record-all run; their ids."""
    from roll_cli.stages.run import collect, run

    collect([SPEC], PLAN, url, runs=1, seed=3, args={"n": 2})
    run(PLAN, url, seed=4, args={"n": 1}, record_all=True)
    with open_store(url, create=False) as s:
        runs = {r.command: r.id for r in s.runs()}
    return {"collected": runs["collect"], "record_all": runs["run"]}


@pytest.fixture(scope="module")
def kitchen(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, int]]:
    """A real SQLite store with two real kitchen runs (made once for the module)."""
    url = f"sqlite:///{tmp_path_factory.mktemp('mcap') / 'roll.db'}"
    return url, _record(url)


def expected(url: str, run_id: int, *, all_fluents: bool = False) -> dict[str, list[int]]:
    """What the export must hold, from the store's rows by plain SQL: per topic, the sorted log times (ns)."""
    eng = sa.create_engine(url)
    out: dict[str, list[int]] = defaultdict(list)
    try:
        with eng.connect() as c:
            for tb, te in c.execute(sa.text("SELECT t_begin, t_end FROM tasks WHERE run_id = :r"), {"r": run_id}):
                out["/tasks"] += [_ns(tb)] + ([] if te is None else [_ns(te)])
            autos = set()
            for a, tb, te in c.execute(sa.text("SELECT automaton, t_begin, t_end FROM experiences WHERE run_id = :r"),
                                       {"r": run_id}):
                autos.add(a)
                out[f"/activations/{a}"] += [_ns(tb)] + ([] if te is None else [_ns(te)])
            data = c.execute(sa.text("SELECT e.automaton, d.name, d.t FROM data_values d JOIN experiences e "
                                     "ON e.id = d.experience_id WHERE e.run_id = :r"), {"r": run_id}).all()
    finally:
        eng.dispose()
    for a, name, t in data:
        if a not in BUILTIN:
            out[f"/data/{a}/{name}"].append(_ns(t))
        elif a == "record-all":
            if name == "robot":
                out["/robot/pose"].append(_ns(t))
            if all_fluents:
                out[f"/fluents/{name}"].append(_ns(t))
        elif "record-all" not in autos:  # the 2 Hz trace is the pose only without a tick-rate one
            out["/robot/pose"].append(_ns(t))
    return {k: sorted(v) for k, v in out.items()}


def read_back(path: Path) -> dict[str, Any]:
    """The file read with the mcap reader: per topic the log times in file order, the messages, the schemas."""
    import jsonschema
    from mcap.reader import make_reader

    times: dict[str, list[int]] = defaultdict(list)
    messages: dict[str, list[dict[str, Any]]] = defaultdict(list)
    schemas: dict[str, str] = {}
    validators: dict[int, Any] = {}
    last = -1
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema, channel, msg in reader.iter_messages(log_time_order=False):  # as written
            assert schema is not None and schema.encoding == "jsonschema" and channel.message_encoding == "json"
            assert msg.log_time == msg.publish_time
            assert msg.log_time >= last, "messages are written in simulated-time order"
            last = msg.log_time
            assert msg.sequence == len(times[channel.topic]), "sequence numbers count each channel's messages"
            if schema.id not in validators:
                validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            body = json.loads(msg.data)
            validators[schema.id].validate(body)
            times[channel.topic].append(msg.log_time)
            messages[channel.topic].append(body)
            schemas[channel.topic] = schema.name
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        counts = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0) for c in summary.channels.values()}
    return {"times": dict(times), "messages": dict(messages), "schemas": schemas, "meta": meta,
            "library": header.library, "counts": counts}


def export(url: str, run_id: int, out: Path, *extra: str) -> dict[str, Any]:
    code, stdout, stderr = roll_store("export", "--store", url, "--run", str(run_id), "-f", "mcap", "--out", str(out),
                                      "--json", *extra)
    assert code == 0, (stdout, stderr)
    return json.loads(stdout)


def check_against_store(url: str, run_id: int, out: Path, *, all_fluents: bool = False) -> dict[str, Any]:
    """Export, read back, and compare every channel's count and timestamps with the store's rows."""
    summary = export(url, run_id, out, *(["--all-fluents"] if all_fluents else []))
    got = read_back(out)
    want = expected(url, run_id, all_fluents=all_fluents)
    assert {k: sorted(v) for k, v in got["times"].items()} == want
    assert got["counts"] == {k: len(v) for k, v in want.items()} == summary["channels"]
    assert summary["messages"] == sum(len(v) for v in want.values())
    everything = sorted(t for v in want.values() for t in v)
    assert (summary["start_ns"], summary["end_ns"]) == (everything[0], everything[-1])
    assert got["meta"]["roll.run"]["id"] == str(run_id) and got["library"].startswith("roll ")
    assert got["schemas"]["/tasks"] == "foxglove.Log"
    return got


def test_collected_run_matches_the_store(kitchen: tuple[str, dict[str, int]], tmp_path: Path) -> None:
    url, runs = kitchen
    got = check_against_store(url, runs["collected"], tmp_path / "run.mcap")
    topics = set(got["times"])
    assert {"/tasks", "/robot/pose", "/activations/navigation", "/activations/robot-path",
            "/data/navigation/start", "/data/navigation/time", "/data/navigation/outcome"} <= topics
    assert not any(t.startswith("/fluents/") for t in topics)
    assert got["schemas"]["/robot/pose"] == "foxglove.PoseInFrame"
    assert got["meta"]["roll.run"]["pose_source"] == "robot-path"
    # the poses are the stored trace, yaw as a quaternion about z, in the world frame
    with open_store(url, create=False) as s:
        trace = [d for e in s.experiences("robot-path", run_id=runs["collected"]) for d in e.data]
    poses = got["messages"]["/robot/pose"]
    assert len(poses) == len(trace) > 10
    for d, m in zip(sorted(trace, key=lambda d: d.t), poses, strict=True):
        p, q = m["pose"]["position"], m["pose"]["orientation"]
        assert m["frame_id"] == "world" and (p["x"], p["y"], p["z"]) == (d.value.x, d.value.y, d.value.z)
        assert math.isclose(2 * math.atan2(q["z"], q["w"]), d.value.yaw, abs_tol=1e-9)
        assert m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"] == _ns(d.t)
    # the task log names each task's path; a task begins before its children and ends after them
    log = got["messages"]["/tasks"]
    with open_store(url, create=False) as s:
        tasks = s.tasks(runs["collected"])
    assert {m["name"] for m in log} == {t.path for t in tasks}
    assert log[0]["message"].startswith(f"begin {tasks[0].path}") and log[-1]["message"].startswith(
        f"end {tasks[0].path}")
    open_tasks: list[str] = []  # a sequential plan: the log nests like the tree, also at equal times
    for m in log:
        event, path = m["message"].split(" (")[0].split(" ", 1)
        if event == "begin":
            open_tasks.append(path)
        else:
            assert open_tasks.pop() == path, m
    assert open_tasks == []
    nav = got["messages"]["/activations/navigation"]
    assert [m["event"] for m in nav] == ["begin", "end"] * (len(nav) // 2)
    assert all(m["task_path"].endswith("/navigate") for m in nav)


def test_record_all_run_pose_at_every_tick_and_all_fluents(kitchen: tuple[str, dict[str, int]],
                                                           tmp_path: Path) -> None:
    url, runs = kitchen
    rid = runs["record_all"]
    with open_store(url, create=False) as s:
        ticks = s.run(rid).ticks
    got = check_against_store(url, rid, tmp_path / "plain.mcap")
    assert len(got["times"]["/robot/pose"]) == ticks  # the robot fluent at every tick, not the 2 Hz trace
    assert got["meta"]["roll.run"]["pose_source"] == "record-all"
    assert not any(t.startswith("/fluents/") for t in got["times"])
    full = check_against_store(url, rid, tmp_path / "all.mcap", all_fluents=True)
    fluents = {t for t in full["times"] if t.startswith("/fluents/")}
    assert {"/fluents/robot", "/fluents/carrying", "/fluents/timestep"} <= fluents and len(fluents) >= 10
    assert all(len(full["times"][f]) == ticks for f in fluents)
    first = full["messages"]["/fluents/robot"][0]
    assert set(first["value"]) == {"x", "y", "z", "yaw"} and first["tick"] is not None


def test_all_fluents_needs_a_record_all_run(kitchen: tuple[str, dict[str, int]], tmp_path: Path) -> None:
    url, runs = kitchen
    out = tmp_path / "x.mcap"
    code, stdout, stderr = roll_store("export", "--store", url, "--run", str(runs["collected"]), "-f", "mcap",
                                      "--out", str(out), "--all-fluents")
    assert code == 2 and "--record-all" in stderr and len(stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def _synthetic(url: str) -> int:
    """A run with failed tasks, nested and cut-off activations, values of every kind, two spec versions of one
    automaton, and no trace; a later run records the newest spec version (so run 1's is not the newest)."""
    h1, h2 = "a" * 64, "b" * 64
    with open_store(url) as s:
        sid1 = s.register_spec("experience", "kitchen", h1, factory.SPEC_TEXT)
        sid2 = s.register_spec("experience", "kitchen", h2, factory.SPEC_TEXT + "# v2\n")
        rid = s.begin_run(factory.info(), datetime.now(UTC))
        s.finish_run(rid, factory.summary(), factory.tree(h1) + factory.tree(h2, n_places=1, key0=100, tag="v2"),
                     {h1: sid1, h2: sid2})
        later = s.begin_run(factory.info(seed=9), datetime.now(UTC))
        s.finish_run(later, factory.summary(), factory.tree(h2, n_places=1), {h2: sid2})
    return rid


def test_synthetic_run_every_kind_and_spec_version(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'syn.db'}"
    rid = _synthetic(url)
    got = check_against_store(url, rid, tmp_path / "syn.mcap")
    assert "/robot/pose" not in got["times"]  # no trace, no record-all: no pose channel
    assert len(got["times"]["/activations/place"]) == 2 * 3  # both spec versions' activations, begin and end
    assert len(got["times"]["/activations/place/grip"]) == 2 * 6 - 2  # two are cut off: no end
    levels = {m["message"].split(" (")[0]: m["level"] for m in got["messages"]["/tasks"]}
    assert levels["end /set-the-table/grip"] == 4 and levels["end /set-the-table/navigate"] == 2  # ERROR, INFO
    nan = got["messages"]["/data/place/nan"]
    assert {m["value"] for m in nan} == {"nan"}
    assert {json.dumps(m["value"], sort_keys=True) for m in got["messages"]["/data/place/where"]} == {
        json.dumps({"place": "table", "xs": [1, 2.5, "a"]}, sort_keys=True)}


@pytest.mark.postgres
def test_postgres_runs_match_the_store(pg_url: str, tmp_path: Path) -> None:
    runs = _record(pg_url)
    check_against_store(pg_url, runs["collected"], tmp_path / "pg.mcap")
    got = check_against_store(pg_url, runs["record_all"], tmp_path / "pg-all.mcap", all_fluents=True)
    assert any(t.startswith("/fluents/") for t in got["times"])


def _one_error(code: int, stderr: str, *words: str) -> None:
    lines = stderr.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), (code, stderr)
    for w in words:
        assert w in lines[0], (w, stderr)


def test_refusals_write_nothing(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    url = f"sqlite:///{db}"
    rid = _synthetic(url)
    out = tmp_path / "run.mcap"

    def ex(*args: str) -> tuple[int, str, str]:
        return roll_store("export", "--store", url, *args)

    def refused(args: list[str], *words: str) -> None:
        code, _out, err = ex(*args)
        _one_error(code, err, *words)

    before = sorted(p.name for p in tmp_path.iterdir())
    code, _o, err = ex("--run", "999", "-f", "mcap", "--out", str(out))
    _one_error(code, err, "no run 999")
    code, o, err = ex("--run", "999", "-f", "mcap", "--out", str(out), "--json")
    assert code == 2 and "no run 999" in json.loads(o)["error"]["message"]
    refused(["-f", "mcap", "--out", str(out)], "--run")
    refused(["--run", str(rid), "-f", "mcap"], "--out")
    refused(["--run", str(rid), "-f", "csv", "--out", str(out)], "mcap")
    refused(["--run", str(rid), "-f", "mcap", "-a", "place", "--out", str(out)], "--automaton")
    refused(["--run", str(rid), "-f", "mcap", "--out", str(db), "--force"], "store")
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no file, no temporary file left

    # an existing file: refused without --force; with it, only an MCAP file roll wrote is replaced
    export(url, rid, out)
    first = out.read_bytes()
    refused(["--run", str(rid), "-f", "mcap", "--out", str(out)], "exists")
    assert out.read_bytes() == first
    export(url, rid, out, "--force")
    assert read_back(out)["meta"]["roll.run"]["id"] == str(rid)
    mine = tmp_path / "notes.mcap"
    mine.write_bytes(b"my own notes, not an MCAP file\n")
    refused(["--run", str(rid), "-f", "mcap", "--out", str(mine), "--force"], "not an MCAP file roll wrote")
    assert mine.read_bytes() == b"my own notes, not an MCAP file\n"
    from mcap.writer import Writer

    theirs = tmp_path / "theirs.mcap"  # an MCAP file another tool wrote is the user's too
    with open(theirs, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="another-recorder 2.0")
        w.finish()
    kept = theirs.read_bytes()
    refused(["--run", str(rid), "-f", "mcap", "--out", str(theirs), "--force"], "not an MCAP file roll wrote")
    assert theirs.read_bytes() == kept
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*before, "run.mcap", "notes.mcap", "theirs.mcap"])


def test_an_incomplete_run_is_refused_not_written_empty(tmp_path: Path) -> None:
    """F6: a run cut off (killed with -9 after ``begin_run``: status running, no tasks, no activations) is one
    line, exit 2, and no file -- not an empty MCAP file that looks like a run that did nothing."""
    db = tmp_path / "s.db"
    url = f"sqlite:///{db}"
    done = _synthetic(url)
    with open_store(url) as s:
        cut = s.begin_run(factory.info(seed=11), datetime.now(UTC))  # what a killed run leaves
        assert s.run(cut).incomplete
    out = tmp_path / "cut.mcap"
    code, _o, err = roll_store("export", "--store", url, "--run", str(cut), "-f", "mcap", "--out", str(out))
    _one_error(code, err, f"run {cut} is incomplete", "nothing to export")
    code, o, _e = roll_store("export", "--store", url, "--run", str(cut), "-f", "mcap", "--out", str(out), "--json")
    assert code == 2 and "incomplete" in json.loads(o)["error"]["message"]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["s.db"]
    export(url, done, out)  # a finished run of the same store still exports
    assert read_back(out)["meta"]["roll.run"]["id"] == str(done)
