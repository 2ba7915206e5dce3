"""``roll store export -f parquet`` writes typed columns (read back with pyarrow): numbers
float64, booleans bool, text string, poses struct<x, y, z, yaw>, interval samples lists,
timestamps timestamp[us, UTC], no column of Arrow type null; and the feature rows of an
abstraction export too (``--abstraction NAME``)."""

from __future__ import annotations

import csv
import io
import json
import math
from datetime import UTC, datetime
from pathlib import Path

import pytest

from roll_cli.core.enums import DataEvent, TaskStatus
from roll_cli.core.geometry import Pose
from roll_cli.core.records import Datum, Experience
from roll_cli.store import open_store
from tests.store import factory
from tests.store.cli import roll_store as _roll

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

H = "e" * 64
POSE = pa.struct([("x", pa.float64()), ("y", pa.float64()), ("z", pa.float64()), ("yaw", pa.float64())])
UTC_US = pa.timestamp("us", tz="UTC")


def _drive(key: int, p: int) -> Experience:
    """A ``drive`` activation with a pose sampled over its interval and a mixed datum."""
    return Experience(
        key=key, automaton="drive", spec_hash=H, parent_key=None, occurrence=p, task_id=2, t_begin=float(p),
        t_end=p + 1.0, outcome=TaskStatus.SUCCEEDED,
        data=(Datum("path", DataEvent.INTERVAL, p + 0.1, Pose(0.0, 0.1 * p, 0.0, 0.5), seq=0),
              Datum("path", DataEvent.INTERVAL, p + 0.6, Pose(0.5, 0.1 * p, 0.0, 0.6), seq=1),
              Datum("mixed", DataEvent.END, p + 1.0, 1.5 if p == 0 else "late")),
    )


def _fill(url: str) -> int:
    with open_store(url) as s:
        sid = s.register_spec("experience", "kitchen", H, factory.SPEC_TEXT)
        run_id = s.begin_run(factory.info(), datetime.now(UTC))
        s.finish_run(run_id, factory.summary(), [*factory.tree(H), _drive(100, 0), _drive(101, 1)], {H: sid})
    return run_id


def _export(url: str, target: Path, *args: str) -> dict[str, object]:
    code, out, err = _roll("export", *args, "-f", "parquet", "-o", str(target), "--store", url, "--json")
    assert code == 0, err
    return json.loads(out)


def test_experience_columns_are_typed(store_url: str, tmp_path: Path) -> None:
    _fill(store_url)
    target = tmp_path / "place.parquet"
    summary = _export(store_url, target, "-a", "place")
    table = pq.read_table(target)
    types = dict(zip(table.schema.names, table.schema.types, strict=True))
    assert not [c for c, t in types.items() if pa.types.is_null(t)]
    assert types["id"] == pa.int64() and types["parent_id"] == pa.int64()
    assert types["collected_at"] == UTC_US
    assert types["robot@begin"] == POSE and types["robot@end"] == POSE
    assert types["count@begin"] == pa.float64() and types["nan@end"] == pa.float64()
    assert types["ok@end"] == pa.bool_() and types["tag@begin"] == pa.string()
    assert types["where@end"] == pa.string()  # a structure: JSON text
    # a datum null in every row is left out, and said so
    assert "none@end" not in types and summary["null_columns"] == ["none@end"]
    assert summary["columns"] == table.schema.names
    assert json.loads(table.schema.metadata[b"roll.null_columns"]) == ["none@end"]
    rows = table.to_pylist()
    assert rows[0]["robot@begin"] == {"x": 1.0, "y": 2.0, "z": 0.0, "yaw": 0.25}
    assert rows[1]["robot@end"] == {"x": 4.0, "y": -1.5, "z": 0.1, "yaw": -3.0}
    assert rows[0]["ok@end"] is True and rows[0]["count@begin"] == 3.0 and math.isnan(rows[0]["nan@end"])
    assert json.loads(rows[0]["where@end"]) == {"place": "table", "xs": [1, 2.5, "a"]}
    assert rows[0]["collected_at"].tzinfo is not None and rows[0]["parent_id"] is None


def test_interval_samples_are_lists_and_mixed_kinds_json_text(store_url: str, tmp_path: Path) -> None:
    _fill(store_url)
    grips = tmp_path / "grip.parquet"
    _export(store_url, grips, "-a", "place/grip")
    t = pq.read_table(grips)
    assert t.schema.field("dist@interval").type == pa.list_(pa.float64())
    assert t.schema.field("force@end").type == pa.float64()
    assert t.column("dist@interval").to_pylist()[0] == [0.3, 0.2, 0.1]
    drives = tmp_path / "drive.parquet"
    _export(store_url, drives, "-a", "drive")
    t = pq.read_table(drives)
    assert t.schema.field("path@interval").type == pa.list_(POSE)
    assert t.column("path@interval").to_pylist()[1] == [{"x": 0.0, "y": 0.1, "z": 0.0, "yaw": 0.5},
                                                        {"x": 0.5, "y": 0.1, "z": 0.0, "yaw": 0.6}]
    assert t.schema.field("mixed@end").type == pa.string()
    assert t.column("mixed@end").to_pylist() == ["1.5", "late"]


NAV = "f" * 64


def _abstract(url: str) -> None:
    at = "2026-01-02T03:04:05.123456+00:00"
    with open_store(url) as s:
        s.write_abstract_rows("navigation", NAV, [
            (7, {"duration": 6.6, "carrying": 0, "plan": "set-the-table", "ok": True, "gone": None,
                 "goal": {"x": 1.0, "y": 2.0, "z": 0.0, "yaw": 0.5}, "@collected_at": at}),
            (9, {"duration": 16.4, "carrying": 1, "plan": "cook-pasta", "ok": False, "gone": None,
                 "goal": {"x": 3.0, "y": 1.0, "z": 0.0, "yaw": 0.0}, "@collected_at": at}),
        ])
        s.write_abstract_rows("navigation", "0" * 64, [(7, {"duration": 1.0})])  # an older version
        s.write_abstract_rows("navigation", NAV, [(11, {"duration": 2.0, "carrying": 0, "plan": "x", "ok": True,
                                                        "gone": None, "goal": None})])


def test_abstraction_rows_export_typed(store_url: str, tmp_path: Path) -> None:
    _abstract(store_url)
    target = tmp_path / "nav.parquet"
    summary = _export(store_url, target, "--abstraction", "navigation")
    t = pq.read_table(target)
    types = dict(zip(t.schema.names, t.schema.types, strict=True))
    assert t.schema.names == ["source_id", "seq", "collected_at", "abstracted_at", "duration", "carrying", "plan",
                              "ok", "goal"]
    assert types["source_id"] == pa.int64() and types["collected_at"] == UTC_US and types["abstracted_at"] == UTC_US
    assert types["duration"] == pa.float64() and types["carrying"] == pa.int64() and types["ok"] == pa.bool_()
    assert types["plan"] == pa.string() and types["goal"] == POSE
    assert summary["null_columns"] == ["gone"]
    rows = t.to_pylist()
    assert [r["source_id"] for r in rows] == [7, 9, 11]  # the newest version's rows only
    assert rows[0]["collected_at"] == datetime(2026, 1, 2, 3, 4, 5, 123456, tzinfo=UTC)
    assert rows[1]["goal"] == {"x": 3.0, "y": 1.0, "z": 0.0, "yaw": 0.0} and rows[2]["goal"] is None
    old = tmp_path / "old.parquet"
    _export(store_url, old, "--abstraction", "navigation", "--spec-hash", "0000")
    assert pq.read_table(old).column("duration").to_pylist() == [1.0]


def test_abstraction_rows_export_as_csv(store_url: str, tmp_path: Path) -> None:
    _abstract(store_url)
    code, out, err = _roll("export", "--abstraction", "navigation", "--store", store_url)
    assert code == 0, err
    rows = list(csv.DictReader(io.StringIO(out)))
    assert [r["source_id"] for r in rows] == ["7", "9", "11"] and rows[0]["plan"] == "set-the-table"
    assert rows[0]["collected_at"] == "2026-01-02T03:04:05.123456+00:00" and "@collected_at" not in rows[0]
    assert json.loads(rows[0]["goal"]) == {"x": 1.0, "y": 2.0, "z": 0.0, "yaw": 0.5}


@pytest.mark.parametrize("args, words", [
    (["--abstraction", "nosuch"], "no rows of abstraction 'nosuch'"),
    (["--abstraction", "navigation", "--spec-hash", "abc"], "has no version 'abc'"),
    (["--abstraction", "navigation", "-a", "place"], "give one of --automaton/-a"),
    ([], "give one of --automaton/-a"),
])
def test_bad_export_selections(store_url: str, tmp_path: Path, args: list[str], words: str) -> None:
    _abstract(store_url)
    target = tmp_path / "x.parquet"
    code, _, err = _roll("export", *args, "-f", "parquet", "-o", str(target), "--store", store_url)
    assert code == 2 and words in err, err
    assert not target.exists()
