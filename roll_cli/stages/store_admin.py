"""Store administration for the ``roll store`` commands: init, upgrade, runs, show, stats,
export and prune. The CLI calls only these functions; they open and close the store."""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timedelta
from enum import StrEnum
from pathlib import Path
from typing import IO, Any

from roll_cli.core.durations import parse_duration as _parse_duration
from roll_cli.core.errors import RollError, StoreError
from roll_cli.core.geometry import Pose
from roll_cli.core.values import to_plain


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
def _opened(url: str, *, create: bool = False, upgrade: bool = False, verify: bool = False) -> Iterator[Any]:
    from roll_cli.store import open_store

    store = open_store(url, create=create, upgrade=upgrade, verify=verify)
    try:
        yield store
    finally:
        store.close()


def init_store(url: str) -> dict[str, Any]:
    """Create a store (or check an existing one is at this code's schema and, for a SQLite
    file, undamaged: ``PRAGMA quick_check``)."""
    with _opened(url, create=True, verify=True) as s:
        return {"store": s.url, "backend": s.backend, "revision": s.revision(),
                "created": s.opened_at_revision is None}


def upgrade_store(url: str) -> dict[str, Any]:
    """Upgrade a store's schema to this code's (creating it if it is new); a damaged SQLite
    file is refused before anything is written (``PRAGMA quick_check``)."""
    with _opened(url, create=True, upgrade=True, verify=True) as s:
        return {"store": s.url, "backend": s.backend, "before": s.opened_at_revision, "after": s.revision()}


def list_runs(url: str, limit: int | None = None) -> list[Any]:
    """Runs, newest first (:class:`roll_cli.store.RunRow`)."""
    with _opened(url) as s:
        return s.runs(limit=limit)


@dataclass(frozen=True, slots=True)
class Shown:
    """What ``roll store show`` shows: a run (with tasks and experience counts) or one
    experience tree."""

    kind: str  # "run" | "experience"
    run: Any = None
    tasks: tuple[Any, ...] = ()
    experience_counts: tuple[tuple[str, int], ...] = ()
    experience: Any = None

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        if self.kind == "run":
            return {"run": self.run.to_json(), "experiences": dict(self.experience_counts),
                    "tasks": [{"id": t.id, "parent_id": t.parent_id, "path": t.path, "kind": str(t.kind),
                               "name": t.name, "label": t.label, "args": dict(t.args),
                               "status": str(t.status), "failure_class": t.failure_class,
                               "failure_message": t.failure_message, "t_begin": t.t_begin,
                               "t_end": t.t_end, "result": t.result, "locals": dict(t.locals)}
                              for t in self.tasks]}
        return {"experience": self.experience.to_json()}


def parse_ref(ref: str) -> tuple[str, int]:
    """``run:12``, ``exp:40`` (or ``experience:40``) or a bare run id."""
    m = re.fullmatch(r"\s*(?:(run|exp|experience):)?(\d+)\s*", ref)
    if not m:
        raise RollError(f"not a run or experience: {ref!r} (use e.g. run:12, exp:40 or 12)")
    kind = "experience" if m.group(1) in ("exp", "experience") else "run"
    return kind, int(m.group(2))


def show(url: str, ref: str) -> Shown:
    """Look up a run or an experience."""
    kind, ident = parse_ref(ref)
    with _opened(url) as s:
        if kind == "experience":
            return Shown("experience", experience=s.experience(ident))
        run = s.run(ident)
        tasks = tuple(s.tasks(ident))
        counts = s.experience_counts(ident)
        return Shown("run", run=run, tasks=tasks, experience_counts=tuple(counts.items()))


def store_stats(url: str) -> Any:
    """Counts over the store (:class:`roll_cli.store.StoreStats`), after a SQLite file's
    integrity check (``PRAGMA quick_check``; the command to ask whether a store is sound)."""
    with _opened(url, verify=True) as s:
        return s.stats()


def prune(url: str, *, older_than: str | None = None, keep_last: int | None = None,
          automaton: str | None = None) -> int:
    """Remove old activations (with descendants and data); returns how many rows went.

    Raises:
        StoreError: ``automaton`` has no experiences in the store (a typo would otherwise
            remove nothing and look like success; ``export`` refuses it the same way).
    """
    if older_than is None and keep_last is None:
        raise RollError("give --older-than DURATION and/or --keep-last N")
    age = parse_duration(older_than) if older_than is not None else None
    with _opened(url) as s:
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


def _text_cell(v: Any) -> Any:
    v = _cell(v)
    if isinstance(v, list | dict):
        return json.dumps(v)
    return v


def export(url: str, automaton: str, fmt: str = "csv", out: str | Path | None = None, *,
           spec_hash: str | None = None, stdout: IO[str] | None = None) -> dict[str, Any]:
    """Write the flattened experiences of an automaton as CSV, JSON lines or Parquet.

    Args:
        url: The store.
        automaton: The automaton's path.
        fmt: ``csv``, ``jsonl`` or ``parquet`` (needs pyarrow; needs ``out``).
        out: The file to write; ``None`` writes CSV/JSON lines to ``stdout``.
        spec_hash: The spec version (default: the newest activation's).
        stdout: Where to write without ``out``.

    Returns:
        ``{"rows": n, "columns": [...], "out": path or None}``.
    """
    try:
        kind = ExportFormat(fmt)
    except ValueError:
        raise RollError(f"unknown export format {fmt!r}; use csv, jsonl or parquet") from None
    if kind is ExportFormat.PARQUET:
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise RollError("parquet export needs pyarrow, which is not installed (pip install pyarrow); "
                            "use --format csv or jsonl") from None
        if out is None:
            raise RollError("parquet export needs --out FILE")
    with _opened(url) as s:
        cols, rows = s.flatten(automaton, spec_hash=spec_hash)
    if not rows:
        raise StoreError(f"no experiences of automaton {automaton!r} in {url}")
    path = Path(out) if out is not None else None
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    if kind is ExportFormat.PARQUET:
        assert path is not None
        table = pa.table({c: [_text_cell(r[i]) for r in rows] for i, c in enumerate(cols)})
        pq.write_table(table, path)
    else:
        buf: IO[str]
        buf = path.open("w", encoding="utf-8", newline="") if path is not None else (stdout or io.StringIO())
        try:
            _write_text(buf, kind, cols, rows)
        finally:
            if path is not None:
                buf.close()
    return {"rows": len(rows), "columns": cols, "out": str(path) if path is not None else None}


def _write_text(buf: IO[str], kind: ExportFormat, cols: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    if kind is ExportFormat.CSV:
        w = csv.writer(buf)
        w.writerow(cols)
        for r in rows:
            w.writerow([("" if v is None else _text_cell(v)) for v in r])
    else:
        for r in rows:
            buf.write(json.dumps({c: _cell(v) for c, v in zip(cols, r, strict=True)}) + "\n")
