"""Store administration for the ``roll store`` commands: init, upgrade, runs, show, stats,
export and prune. The CLI calls only these functions; they open and close the store."""

from __future__ import annotations

import csv
import io
import itertools
import math
import re
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timedelta
from enum import StrEnum
from pathlib import Path
from typing import IO, Any

from roll_cli.core.durations import parse_duration as _parse_duration
from roll_cli.core.errors import RollError, StoreError
from roll_cli.core.geometry import Pose
from roll_cli.core.values import strict_json, to_plain


class ExportFormat(StrEnum):
    """File formats of ``roll store export``."""

    CSV = "csv"
    JSONL = "jsonl"
    PARQUET = "parquet"


def parse_duration(text: str) -> timedelta:
    """Parse ``7d``, ``12h``, ``30m``, ``45s``, ``2w`` or combinations such as ``1d12h``
    (:func:`roll_cli.core.durations.parse_duration`).

    Raises:
        RollError: The text is not such a duration.
    """
    try:
        return timedelta(seconds=_parse_duration(text))
    except ValueError as exc:
        raise RollError(str(exc)) from None


@contextmanager
def _opened(url: str, *, create: bool = False, upgrade: bool = False, verify: bool = False, write: bool = False,
            lock_timeout: float | None = None) -> Iterator[Any]:
    """The store, opened for reading only unless ``create``, ``upgrade`` or ``write``
    (:func:`roll_cli.store.open_store`: a read open never writes, works on read-only
    media and leaves no side file)."""
    from roll_cli.store import open_store

    readonly = not (create or upgrade or write)
    store = open_store(url, create=create, upgrade=upgrade, verify=verify, readonly=readonly,
                       lock_timeout=lock_timeout)
    try:
        yield store
    finally:
        store.close()


def init_store(url: str, *, lock_timeout: float | None = None) -> dict[str, Any]:
    """Create a store (or check an existing one is at this code's schema and, for a SQLite
    file, undamaged: ``PRAGMA quick_check``)."""
    with _opened(url, create=True, verify=True, lock_timeout=lock_timeout) as s:
        return {"store": s.url, "backend": s.backend, "revision": s.revision(),
                "created": s.opened_at_revision is None}


def upgrade_store(url: str, *, lock_timeout: float | None = None) -> dict[str, Any]:
    """Upgrade a store's schema to this code's (creating it if it is new); a damaged SQLite
    file is refused before anything is written (``PRAGMA quick_check``)."""
    with _opened(url, create=True, upgrade=True, verify=True, lock_timeout=lock_timeout) as s:
        return {"store": s.url, "backend": s.backend, "before": s.opened_at_revision, "after": s.revision()}


def list_runs(url: str, limit: int | None = None, *, lock_timeout: float | None = None) -> list[Any]:
    """Runs, newest first (:class:`roll_cli.store.RunRow`)."""
    with _opened(url, lock_timeout=lock_timeout) as s:
        return s.runs(limit=limit)


#: Default bound of ``roll store show``: data values and children per activation, tasks per run.
SHOW_LIMIT = 100


@dataclass(frozen=True, slots=True)
class Shown:
    """What ``roll store show`` shows: a run (with tasks and experience counts) or one
    experience tree, bounded by a limit (``tasks_total`` counts all the run's tasks)."""

    kind: str  # "run" | "experience"
    run: Any = None
    tasks: tuple[Any, ...] = ()
    experience_counts: tuple[tuple[str, int], ...] = ()
    experience: Any = None
    tasks_total: int = 0

    @property
    def tasks_omitted(self) -> int:
        """Tasks left out by the limit."""
        return max(0, self.tasks_total - len(self.tasks))

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        if self.kind == "run":
            out = {"run": self.run.to_json(), "experiences": dict(self.experience_counts),
                   "tasks": [{"id": t.id, "parent_id": t.parent_id, "path": t.path, "kind": str(t.kind),
                              "name": t.name, "label": t.label, "args": dict(t.args),
                              "status": str(t.status), "failure_class": t.failure_class,
                              "failure_message": t.failure_message, "t_begin": t.t_begin,
                              "t_end": t.t_end, "result": t.result, "locals": dict(t.locals)}
                             for t in self.tasks]}
            if self.tasks_omitted:
                out["tasks_omitted"] = self.tasks_omitted
            return out
        return {"experience": self.experience.to_json()}


def parse_ref(ref: str) -> tuple[str, int]:
    """``run:12``, ``exp:40`` (or ``experience:40``) or a bare run id."""
    m = re.fullmatch(r"\s*(?:(run|exp|experience):)?(\d+)\s*", ref)
    if not m:
        raise RollError(f"not a run or experience: {ref!r} (use e.g. run:12, exp:40 or 12)")
    kind = "experience" if m.group(1) in ("exp", "experience") else "run"
    return kind, int(m.group(2))


def show(url: str, ref: str, limit: int | None = SHOW_LIMIT, *, lock_timeout: float | None = None) -> Shown:
    """Look up a run or an experience, reading at most ``limit`` tasks, or data values and
    children per activation (``None``: everything)."""
    kind, ident = parse_ref(ref)
    if limit is not None and limit < 0:
        raise RollError(f"--limit must be 0 or more, got {limit}")
    with _opened(url, lock_timeout=lock_timeout) as s:
        if kind == "experience":
            return Shown("experience", experience=s.experience(ident, limit=limit))
        run = s.run(ident)
        tasks = tuple(s.tasks(ident, limit=limit))
        counts = s.experience_counts(ident)
        return Shown("run", run=run, tasks=tasks, experience_counts=tuple(counts.items()),
                     tasks_total=s.task_count(ident) if limit is not None else len(tasks))


@dataclass(frozen=True, slots=True)
class ExperienceEvent:
    """One step of :func:`stream_experience`: ``begin`` of an activation (its metadata,
    without data or children, and its depth), one ``datum`` of it, or its ``end``."""

    kind: str  # "begin" | "datum" | "end"
    depth: int
    experience: Any = None
    datum: Any = None


def stream_experience(url: str, exp_id: int, *, lock_timeout: float | None = None) -> Iterator[ExperienceEvent]:
    """An experience tree, every value of it, read piece by piece (flat memory): for
    ``roll store show exp:N --all``."""
    with _opened(url, lock_timeout=lock_timeout) as s:
        yield from _stream(s, int(exp_id), 0)


def _stream(s: Any, exp_id: int, depth: int) -> Iterator[ExperienceEvent]:
    meta = s.experience(exp_id, limit=0)
    yield ExperienceEvent("begin", depth, experience=meta)
    for d in s.iter_data(exp_id):
        yield ExperienceEvent("datum", depth, datum=d)
    for c in s.child_ids(exp_id):
        yield from _stream(s, c, depth + 1)
    yield ExperienceEvent("end", depth)


def write_experience_json(events: Iterable[ExperienceEvent], write: Any) -> None:
    """Write the JSON of ``roll store show exp:N --json`` from :func:`stream_experience`
    events, one piece at a time (the same document ``Shown.to_json`` gives)."""
    write('{"experience": ')
    first: list[bool] = []  # per open activation: no child written yet
    in_data = False
    for ev in events:
        if ev.kind == "begin":
            if in_data:
                write('], "children": [')
                in_data = False
            if first:
                if not first[-1]:
                    write(", ")
                first[-1] = False
            head = ev.experience.to_json()
            for k in ("data", "children", "data_omitted", "children_omitted"):
                head.pop(k, None)
            write(strict_json(head)[:-1] + ', "data": [')
            in_data = True
            first.append(True)
            data_first = True
        elif ev.kind == "datum":
            d = ev.datum
            write(("" if data_first else ", ") + strict_json(
                {"name": d.name, "event": str(d.event), "seq": d.seq, "t": d.t, "value": d.value}))
            data_first = False
        else:
            write('], "children": [' if in_data else "")
            in_data = False
            write("]}")
            first.pop()
    write("}\n")


def store_stats(url: str, *, lock_timeout: float | None = None) -> Any:
    """Counts over the store (:class:`roll_cli.store.StoreStats`), after a SQLite file's
    integrity check (``PRAGMA quick_check``; the command to ask whether a store is sound)."""
    with _opened(url, verify=True, lock_timeout=lock_timeout) as s:
        return s.stats()


def prune(url: str, *, older_than: str | None = None, keep_last: int | None = None,
          automaton: str | None = None, lock_timeout: float | None = None) -> int:
    """Remove old activations (with descendants and data); returns how many rows went.

    Raises:
        StoreError: ``automaton`` has no experiences in the store (a typo would otherwise
            remove nothing and look like success; ``export`` refuses it the same way).
    """
    if older_than is None and keep_last is None:
        raise RollError("give --older-than DURATION and/or --keep-last N")
    age = parse_duration(older_than) if older_than is not None else None
    with _opened(url, write=True, lock_timeout=lock_timeout) as s:
        if automaton is not None and not s.spec_hashes(automaton):
            raise StoreError(f"no experiences of automaton {automaton!r} in {url}; nothing removed")
        return int(s.prune(older_than=age, keep_last=keep_last, automaton=automaton))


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


def export(url: str, automaton: str, fmt: str = "csv", out: str | Path | None = None, *,
           spec_hash: str | None = None, stdout: IO[str] | None = None, force: bool = False,
           lock_timeout: float | None = None) -> dict[str, Any]:
    """Write the flattened experiences of an automaton as CSV, JSON lines or Parquet.

    Rows are streamed from the store (:meth:`roll_cli.store.ExperienceStore.iter_flat`),
    so memory stays flat however large the export. A file is written by the rule of
    :mod:`roll_cli.core.outputs`: never over the store or its side files, never over an
    existing file without ``force``, through a temporary file renamed into place.

    Args:
        url: The store.
        automaton: The automaton's path.
        fmt: ``csv``, ``jsonl`` or ``parquet`` (needs pyarrow; needs ``out``).
        out: The file to write; ``None`` writes CSV/JSON lines to ``stdout``.
        spec_hash: The spec version (default: the newest activation's).
        stdout: Where to write without ``out``.
        force: Replace an existing ``out``.

    Returns:
        ``{"rows": n, "columns": [...], "out": path or None}``.
    """
    from roll_cli.core.outputs import atomic_open, atomic_path, check_output
    from roll_cli.stages.session import output_policy

    try:
        kind = ExportFormat(fmt)
    except ValueError:
        raise RollError(f"unknown export format {fmt!r}; use csv, jsonl or parquet") from None
    if kind is ExportFormat.PARQUET:
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise RollError("parquet export needs pyarrow, which is not installed (pip install pyarrow); "
                            "use --format csv or jsonl") from None
        if out is None:
            raise RollError("parquet export needs --out FILE")
    policy = output_policy(force, url)
    path = check_output(out, policy, what="export file") if out is not None else None
    with _opened(url, lock_timeout=lock_timeout) as s:
        cols, rows = s.iter_flat(automaton, spec_hash=spec_hash)
        first = next(rows, None)
        if first is None:
            raise StoreError(f"no experiences of automaton {automaton!r} in {url}")
        stream = itertools.chain((first,), rows)
        if path is None:
            n = _write_text(stdout or io.StringIO(), kind, cols, stream)
        elif kind is ExportFormat.PARQUET:
            with atomic_path(path, policy, checked=True) as tmp:
                n = _write_parquet(tmp, cols, stream, _parquet_types(s, automaton, spec_hash, cols))
        else:
            with atomic_open(path, policy, newline="", checked=True) as fh:
                n = _write_text(fh, kind, cols, stream)
    return {"rows": n, "columns": cols, "out": str(path) if path is not None else None}


def _write_text(buf: IO[str], kind: ExportFormat, cols: Sequence[str], rows: Iterable[Sequence[Any]]) -> int:
    n = 0
    if kind is ExportFormat.CSV:
        w = csv.writer(buf)
        w.writerow(cols)
        plain = _PLAIN_CELLS
        for r in rows:  # numbers and text as they are (csv spells inf and nan as the JSON tags do)
            w.writerow([v if v.__class__ in plain else ("" if v is None else _text_cell(v)) for v in r])
            n += 1
    else:
        for r in rows:
            buf.write(strict_json({c: _cell(v) for c, v in zip(cols, r, strict=True)}) + "\n")
            n += 1
    return n


#: Parquet row groups: activations per group.
PARQUET_GROUP = 2000


def _parquet_types(store: Any, automaton: str, spec_hash: str | None, cols: Sequence[str]) -> dict[str, Any]:
    """A fixed Arrow type per column, so that row groups written one at a time agree:
    the metadata columns by their meaning, a datum column by the kinds of its stored
    values (numbers as float64, booleans as bool, anything else as JSON text)."""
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
        ks = kinds.get(c, set())
        if c.endswith("@interval") or not ks or not ks <= {"num", "bool", "null"}:
            out[c] = pa.string()
        elif ks <= {"bool", "null"}:
            out[c] = pa.bool_()
        else:
            out[c] = pa.float64()
    return out


def _write_parquet(path: Path, cols: Sequence[str], rows: Iterable[Sequence[Any]], types: dict[str, Any]) -> int:
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = pa.schema([(c, types[c]) for c in cols])
    text = {c for c in cols if types[c] == pa.string()}
    n = 0
    with pq.ParquetWriter(path, schema) as writer:
        for group in _batched(rows, PARQUET_GROUP):
            arrays = []
            for i, c in enumerate(cols):
                vals = [r[i] for r in group]
                if c in text:
                    vals = [None if v is None else (v if isinstance(v, str) else _parquet_text(v)) for v in vals]
                arrays.append(pa.array(vals, type=types[c]))
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))
            n += len(group)
    return n


def _batched(rows: Iterable[Sequence[Any]], n: int) -> Iterator[list[Sequence[Any]]]:
    it = iter(rows)
    while group := list(itertools.islice(it, n)):
        yield group


def _parquet_text(v: Any) -> str:
    v = _text_cell(v)
    return v if isinstance(v, str) else strict_json(v)
