"""``roll store ...`` through a small Typer app that mounts ``store_app`` (CliRunner)."""

from __future__ import annotations

import csv
import io
import json
from datetime import UTC, datetime
from pathlib import Path

import pytest

from roll_cli.stages.store_admin import parse_duration, parse_ref
from roll_cli.store import open_store
from tests.store import factory
from tests.store.cli import roll_store as _roll

H = "d" * 64


def _fill(url: str) -> tuple[int, int]:
    with open_store(url) as s:
        sid = s.register_spec("experience", "kitchen", H, factory.SPEC_TEXT)
        run_id = s.begin_run(factory.info(), datetime.now(UTC))
        ids = s.finish_run(run_id, factory.summary(), factory.tree(H), {H: sid})
        s.begin_run(factory.info(seed=8), datetime.now(UTC))
    return run_id, ids[0] if ids else 0


def test_init_upgrade_runs_show_stats(store_url: str) -> None:
    code, out, _ = _roll("init", "--store", store_url, "--json")
    assert code == 0 and json.loads(out)["created"] is True
    code, out, _ = _roll("init", "--store", store_url)
    assert code == 0 and "already initialized" in out
    code, out, _ = _roll("upgrade", "--store", store_url, "--json")
    assert code == 0 and json.loads(out)["before"] == json.loads(out)["after"]
    run_id, _ = _fill(store_url)
    code, out, _ = _roll("runs", "--store", store_url, "--json")
    runs = json.loads(out)
    assert code == 0 and [r["complete"] for r in runs] == [False, True] and runs[1]["id"] == run_id
    code, out, _ = _roll("runs", "--store", store_url)
    assert code == 0 and "incomplete" in out and "set-the-table" in out
    for ref in (str(run_id), f"run:{run_id}"):
        code, out, _ = _roll("show", ref, "--store", store_url, "--json")
        got = json.loads(out)
        assert code == 0 and got["run"]["id"] == run_id and got["experiences"] == {"place": 2, "place/grip": 4}
        assert [t["path"] for t in got["tasks"]][0] == "/set-the-table"
    code, out, _ = _roll("show", str(run_id), "--store", store_url)
    assert code == 0 and "navigate" in out and "grip-too-heavy" in out
    with open_store(store_url, create=False) as s:
        place = s.experiences("place")[0]
    code, out, _ = _roll("show", f"exp:{place.id}", "--store", store_url, "--json")
    got = json.loads(out)["experience"]
    assert code == 0 and got["id"] == place.id and len(got["children"]) == 2
    code, out, _ = _roll("show", f"exp:{place.id}", "--store", store_url)
    assert code == 0 and "place/grip" in out and "robot@begin" in out
    code, out, _ = _roll("stats", "--store", store_url, "--json")
    st = json.loads(out)
    assert code == 0 and st["runs"] == 2 and st["runs_incomplete"] == 1 and st["by_automaton"]["place/grip"] == 4
    code, out, _ = _roll("stats", "--store", store_url)
    assert code == 0 and "data values" in out


def test_export_csv_jsonl(store_url: str, tmp_path: Path) -> None:
    _fill(store_url)
    code, out, _ = _roll("export", "--automaton", "place/grip", "--store", store_url)
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 4 and json.loads(rows[0]["dist@interval"]) == [0.3, 0.2, 0.1]
    assert rows[0]["tag@begin"] == "p0g0"
    target = tmp_path / "out" / "place.jsonl"
    code, _, err = _roll("export", "-a", "place", "--format", "jsonl", "--out", str(target), "--store", store_url)
    assert code == 0 and "wrote 2 rows" in err
    lines = [json.loads(x) for x in target.read_text().splitlines()]
    assert lines[0]["robot@begin"] == {"x": 1.0, "y": 2.0, "z": 0.0, "yaw": 0.25}
    assert lines[0]["where@end"] == {"place": "table", "xs": [1, 2.5, "a"]}


def test_export_parquet(store_url: str, tmp_path: Path) -> None:
    _fill(store_url)
    target = tmp_path / "p.parquet"
    code, _, err = _roll("export", "-a", "place", "-f", "parquet", "-o", str(target), "--store", store_url)
    try:
        import pyarrow.parquet as pq
    except ImportError:
        assert code == 2 and "needs pyarrow" in err and not target.exists()
        return
    assert code == 0 and pq.read_table(target).num_rows == 2


def test_prune(store_url: str) -> None:
    _fill(store_url)
    _fill(store_url)
    code, out, _ = _roll("prune", "--keep-last", "2", "--store", store_url, "--json")
    assert code == 0 and json.loads(out) == {"removed": 6}
    code, out, _ = _roll("prune", "--older-than", "7d", "--store", store_url)
    assert code == 0 and "removed 0" in out
    code, out, _ = _roll("prune", "--keep-last", "0", "-a", "place/grip", "--store", store_url)
    assert code == 0 and "removed 4" in out


@pytest.mark.parametrize("args, message", [
    (["prune"], "--older-than"),
    (["prune", "--older-than", "soon"], "not a duration"),
    (["export", "-a", "place", "-f", "xml"], "is not one of 'csv', 'jsonl', 'parquet'"),
    (["export", "-a", "nobody"], "no experiences"),
    (["show", "what:1"], "not a run or experience"),
    (["show", "run:999"], "no run 999"),
    (["show", "exp:999"], "no experience 999"),
])
def test_bad_input_exits_2(store_url: str, args: list[str], message: str) -> None:
    _fill(store_url)
    code, _, err = _roll(*args, "--store", store_url)
    assert code == 2 and message in err and "Traceback" not in err


def test_foreign_store_exits_2_and_is_untouched(tmp_path: Path) -> None:
    p = tmp_path / "essay.txt"
    p.write_text("hello")
    for cmd in (["init"], ["runs"], ["stats"], ["upgrade"]):
        code, _, err = _roll(*cmd, "--store", str(p))
        assert code == 2 and "not a SQLite database" in err and str(p) in err
    assert p.read_text() == "hello"


def test_missing_store_for_reading(tmp_path: Path) -> None:
    code, _, err = _roll("runs", "--store", str(tmp_path / "none.db"))
    assert code == 2 and "roll store init" in err and not (tmp_path / "none.db").exists()


def test_parsers() -> None:
    assert parse_duration("7d").total_seconds() == 7 * 86400
    assert parse_duration("1d12h").total_seconds() == 36 * 3600
    assert parse_duration("90s").total_seconds() == 90 and parse_duration("2w").days == 14
    assert parse_ref("12") == ("run", 12) and parse_ref("exp:4") == ("experience", 4)


@pytest.mark.parametrize("args", [["--keep-last", "1"], ["--older-than", "0s"], ["--keep-last", "0", "--json"]])
def test_prune_refuses_an_unknown_automaton_like_export(store_url: str, args: list[str]) -> None:
    _fill(store_url)
    with open_store(store_url, create=False) as s:
        before = s.stats()
    code, out, err = _roll("prune", *args, "-a", "nosuch", "--store", store_url)
    assert code == 2 and "no experiences of automaton 'nosuch'" in err and "nothing removed" in err, (out, err)
    assert "removed 0" not in out and "Traceback" not in err
    _, _, export_err = _roll("export", "-a", "nosuch", "--store", store_url)
    assert export_err.split("error: ")[1].startswith("no experiences of automaton 'nosuch' in ")  # same style
    with open_store(store_url, create=False) as s:
        after = s.stats()
    assert (after.experiences, after.data_values, after.by_automaton) == (
        before.experiences, before.data_values, before.by_automaton)
    code, out, _ = _roll("prune", *args, "-a", "place/grip", "--store", store_url)
    assert code == 0  # a known automaton still prunes
