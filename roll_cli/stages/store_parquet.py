"""Cells and Parquet for ``roll store export``: how stored values become CSV/JSON
cells, and the typed, row-group-at-a-time Parquet writer (pyarrow is imported inside the
functions). :func:`roll_cli.stages.store_admin.export` uses them."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Iterator, Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from roll_cli.core.geometry import Pose
from roll_cli.core.values import strict_json, to_plain

if TYPE_CHECKING:
    from roll_cli.store import ExperienceStore


def _cell(v: Any) -> Any:
    if isinstance(v, datetime):
        return v.isoformat()
    if isinstance(v, Pose):
        return v.to_json()
    if isinstance(v, list | tuple | dict):
        return to_plain(v)
    return v


_PLAIN_CELLS = frozenset({int, float, str})


def _text_cell(v: Any) -> Any:
    v = _cell(v)
    if isinstance(v, list | dict):
        return strict_json(v)
    if isinstance(v, float) and not math.isfinite(v):
        return strict_json(v).strip('"')
    return v



def _pose_type() -> Any:
    import pyarrow as pa

    return pa.struct([("x", pa.float64()), ("y", pa.float64()), ("z", pa.float64()), ("yaw", pa.float64())])


def _arrow_type(kinds: set[str], *, interval: bool = False) -> Any:
    """The Arrow type of a column whose values have these stored kinds: ``None`` when
    every value is null (the column is left out), JSON text when kinds are mixed or a
    structure; interval samples are a list of the samples' type."""
    import pyarrow as pa

    ks = set(kinds) - {"null"}
    if not ks:
        return None
    if ks <= {"int"}:
        elem: Any = pa.int64()
    elif ks <= {"num", "int"}:
        elem = pa.float64()
    elif ks == {"bool"}:
        elem = pa.bool_()
    elif ks == {"str"}:
        elem = pa.string()
    elif ks == {"pose"}:
        elem = _pose_type()
    else:
        return pa.string()  # JSON text
    return pa.list_(elem) if interval else elem




#: Parquet row groups: activations per group.
PARQUET_GROUP = 2000


def _parquet_types(store: ExperienceStore, automaton: str, spec_hash: str | None, cols: Sequence[str]) -> dict[str, Any]:
    """A fixed Arrow type per column, so that row groups written one at a time agree:
    the metadata columns by their meaning, a datum column by the kinds of its stored
    values (:func:`_arrow_type`). A datum column that is null in every row has no type
    (it is left out)."""
    import pyarrow as pa

    meta = {"id": pa.int64(), "run_id": pa.int64(), "parent_id": pa.int64(), "occurrence": pa.int64(),
            "task_id": pa.int64(), "t_begin": pa.float64(), "t_end": pa.float64(), "duration": pa.float64(),
            "outcome": pa.string(), "failure_class": pa.string(), "collected_at": pa.timestamp("us", tz="UTC"),
            "spec_hash": pa.string()}
    kinds = store.datum_kinds(automaton, spec_hash=spec_hash)
    out: dict[str, Any] = {}
    for c in cols:
        if c in meta:
            out[c] = meta[c]
            continue
        t = _arrow_type(kinds.get(c, set()), interval=c.endswith("@interval"))
        if t is not None:
            out[c] = t
    return out


def _write_parquet(path: Path, cols: Sequence[str], rows: Iterable[Sequence[Any]], types: dict[str, Any],
                   dropped: Sequence[str] = ()) -> int:
    """Write ``rows`` (tuples over ``cols``) to a Parquet file with the columns of
    ``types`` (the others are left out), one row group per :data:`PARQUET_GROUP` rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    kept = [(i, c) for i, c in enumerate(cols) if c in types]
    schema = pa.schema([(c, types[c]) for _i, c in kept],
                       metadata={"roll.null_columns": strict_json(list(dropped))})
    convert = {c: _converter(types[c]) for _i, c in kept}
    n = 0
    with pq.ParquetWriter(path, schema) as writer:
        for group in _batched(rows, PARQUET_GROUP):
            arrays = []
            for i, c in kept:
                conv = convert[c]
                vals = [r[i] for r in group] if conv is None else [None if r[i] is None else conv(r[i]) for r in group]
                arrays.append(pa.array(vals, type=types[c]))
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))
            n += len(group)
    return n


def _converter(t: Any) -> Any:
    """How a stored value becomes a value of Arrow type ``t`` (``None``: as it is)."""
    import pyarrow as pa

    if pa.types.is_string(t):
        return lambda v: v if isinstance(v, str) else _parquet_text(v)
    if pa.types.is_struct(t):
        return _pose_dict
    if pa.types.is_list(t):
        inner = _converter(t.value_type)
        if inner is None:
            return list
        return lambda vs: [None if v is None else inner(v) for v in vs]
    return None


def _pose_dict(v: Any) -> dict[str, float]:
    p = v if isinstance(v, Pose) else Pose(**v)
    return {"x": p.x, "y": p.y, "z": p.z, "yaw": p.yaw}


def _batched(rows: Iterable[Sequence[Any]], n: int) -> Iterator[list[Sequence[Any]]]:
    it = iter(rows)
    while group := list(itertools.islice(it, n)):
        yield group


def _parquet_text(v: Any) -> str:
    v = _text_cell(v)
    return v if isinstance(v, str) else strict_json(v)
