"""Store administration for the ``roll store`` commands: init, upgrade, runs, show, stats,
export and prune. The CLI calls only these functions; they open and close the store.
Cells and the Parquet writer of ``export`` are in :mod:`roll_cli.stages.store_parquet`."""

from __future__ import annotations

import csv
import io
import itertools
import re
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timedelta
from enum import StrEnum
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from roll_cli.core.durations import parse_duration as _parse_duration
from roll_cli.core.errors import RollError, StoreError
from roll_cli.core.geometry import Pose
from roll_cli.core.values import strict_json
from roll_cli.stages.store_parquet import (
    _PLAIN_CELLS,
    _arrow_type,
    _cell,
    _parquet_types,
    _text_cell,
    _write_parquet,
)
from roll_cli.stages.store_parquet import PARQUET_GROUP as PARQUET_GROUP  # re-exported: it was defined here

if TYPE_CHECKING:
    from roll_cli.store import ExperienceStore, RunRow
    from roll_cli.store.campaigns import CampaignRow


class ExportFormat(StrEnum):
    """File formats of ``roll store export``."""

    CSV = "csv"
    JSONL = "jsonl"
    PARQUET = "parquet"
    #: One run (``--run``) for Foxglove: :mod:`roll_cli.stages.export_mcap`.
    MCAP = "mcap"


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
            lock_timeout: float | None = None) -> Iterator[ExperienceStore]:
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


#: Runs ``roll store runs`` lists without ``--limit`` or ``--all``.
RUNS_LIMIT = 50


def list_runs_counted(url: str, limit: int | None = RUNS_LIMIT, *,
                      lock_timeout: float | None = None) -> tuple[list[RunRow], int]:
    """The newest ``limit`` runs (all for ``None``) and the number of runs in the store
    (``COUNT(*)``)."""
    with _opened(url, lock_timeout=lock_timeout) as s:
        rows = s.runs(limit=limit)
        return rows, (len(rows) if limit is None else s.run_count())


def list_campaigns(url: str, *, lock_timeout: float | None = None) -> list[CampaignRow]:
    """Campaigns, newest first, with done, failed, running and missing counts
    (:class:`roll_cli.store.campaigns.CampaignRow`)."""
    with _opened(url, lock_timeout=lock_timeout) as s:
        return s.campaigns()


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


def _stream(s: ExperienceStore, exp_id: int, depth: int) -> Iterator[ExperienceEvent]:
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


def prune_all(url: str, *, older_than: str | None = None, keep_last: int | None = None,
              automaton: str | None = None, models_keep: int | None = None, model: str | None = None,
              drop_task_trees: bool = False, lock_timeout: float | None = None) -> dict[str, Any]:
    """``roll store prune``: old activations (``older_than``, ``keep_last``,
    ``automaton``, :func:`prune`), old model versions (``models_keep``, ``model``:
    :meth:`~roll_cli.store.ExperienceStore.prune_models`) and, with ``drop_task_trees``,
    the task trees of the runs that ended ``older_than`` ago
    (:meth:`~roll_cli.store.ExperienceStore.drop_task_trees`; no experience is removed
    then). Everything is checked before anything is removed.

    Returns:
        ``{"removed": n}`` when activations were pruned, ``{"models_removed": [{"name",
        "version"}, ...]}`` with ``models_keep``, ``{"task_trees_dropped": {"runs",
        "tasks"}}`` with ``drop_task_trees``.
    """
    if model is not None and models_keep is None:
        raise RollError("--model needs --models-keep K")
    if drop_task_trees:
        if older_than is None:
            raise RollError("--drop-task-trees needs --older-than DURATION (the runs whose task trees go)")
        if keep_last is not None or automaton is not None:
            raise RollError("--drop-task-trees keeps every experience: prune activations "
                            "(--keep-last, --automaton) in a separate call")
    elif older_than is None and keep_last is None and models_keep is None:
        raise RollError("give --older-than DURATION and/or --keep-last N, or --models-keep K")
    if models_keep is not None and models_keep < 1:
        raise RollError(f"--models-keep must be >= 1 (the newest version always stays), not {models_keep}")
    age = parse_duration(older_than) if older_than is not None else None
    out: dict[str, Any] = {}
    with _opened(url, write=True, lock_timeout=lock_timeout) as s:
        if model is not None and not s.model_versions(model):
            raise StoreError(f"no model {model!r} in {url}; nothing removed")
        if automaton is not None and not s.spec_hashes(automaton):
            raise StoreError(f"no experiences of automaton {automaton!r} in {url}; nothing removed")
        if not drop_task_trees and (older_than is not None or keep_last is not None):
            out["removed"] = int(s.prune(older_than=age, keep_last=keep_last, automaton=automaton))
        if models_keep is not None:
            out["models_removed"] = [{"name": n, "version": v} for n, v in s.prune_models(models_keep, model)]
        if drop_task_trees:
            assert age is not None
            n_runs, n_tasks = s.drop_task_trees(age)
            out["task_trees_dropped"] = {"runs": n_runs, "tasks": n_tasks}
    return out



def export(url: str, automaton: str | None, fmt: str = "csv", out: str | Path | None = None, *,
           spec_hash: str | None = None, stdout: IO[str] | None = None, force: bool = False,
           lock_timeout: float | None = None, abstraction: str | None = None, run_id: int | None = None,
           all_fluents: bool = False) -> dict[str, Any]:
    """Write the flattened experiences of an automaton, or the feature rows of an
    abstraction, as CSV, JSON lines or Parquet.

    Rows are streamed from the store (:meth:`roll_cli.store.ExperienceStore.iter_flat`,
    :meth:`~roll_cli.store.ExperienceStore.iter_abstract_rows`), so memory stays flat
    however large the export. A file is written by the rule of
    :mod:`roll_cli.core.outputs`: never over the store or its side files, never over an
    existing file without ``force``, through a temporary file renamed into place.

    Parquet columns are typed (:func:`_parquet_types`): numbers ``float64``, booleans
    ``bool``, text ``string``, poses ``struct<x, y, z, yaw>``, interval samples lists of
    those, timestamps ``timestamp[us, UTC]``; a datum that is null in every row is left
    out (named under ``null_columns`` in the result and in the file's metadata), and a
    datum of mixed kinds or a structure is JSON text.

    Args:
        url: The store.
        automaton: The automaton's path (or ``None`` with ``abstraction``).
        fmt: ``csv``, ``jsonl`` or ``parquet`` (needs pyarrow; needs ``out``).
        out: The file to write; ``None`` writes CSV/JSON lines to ``stdout``.
        spec_hash: The spec version (default: the newest activation's); with
            ``abstraction``, the abstraction's version (its content hash or a unique
            prefix of it; default: the version written last).
        stdout: Where to write without ``out``.
        force: Replace an existing ``out``.
        abstraction: Export this abstraction's feature rows instead (one row per
            stored abstract row: ``source_id``, ``seq``, ``collected_at``,
            ``abstracted_at``, then the features).
        run_id: With ``fmt="mcap"`` (and only then): the run to export
            (:func:`roll_cli.stages.export_mcap.export_run`; needs ``out``).
        all_fluents: With ``fmt="mcap"``: also every fluent at every tick of a run
            recorded with ``--record-all``.

    Returns:
        ``{"rows": n, "columns": [...], "out": path or None, "null_columns": [...]}``;
        for MCAP :meth:`roll_cli.stages.export_mcap.McapExport.to_json` (``out``, ``run``,
        ``messages``, ``channels``: messages per topic, ...).
    """
    from roll_cli.core.outputs import atomic_open, atomic_path, check_output
    from roll_cli.stages.session import output_policy

    try:
        kind = ExportFormat(fmt)
    except ValueError:
        raise RollError(f"unknown export format {fmt!r}; use csv, jsonl, parquet or mcap") from None
    if kind is ExportFormat.MCAP:
        return _export_mcap(url, run_id, out, automaton=automaton, abstraction=abstraction, spec_hash=spec_hash,
                            all_fluents=all_fluents, force=force, lock_timeout=lock_timeout)
    if run_id is not None or all_fluents:
        raise RollError("--run and --all-fluents export one run as MCAP: give --format mcap")
    if (automaton is None) == (abstraction is None):
        raise RollError("give one of --automaton/-a AUTOMATON and --abstraction NAME")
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
    dropped: list[str] = []
    with _opened(url, lock_timeout=lock_timeout) as s:
        if abstraction is not None:
            table = _abstraction_table(s, url, abstraction, spec_hash)
        else:
            assert automaton is not None
            table = _automaton_table(s, url, automaton, spec_hash)
        cols = table.columns
        if path is None:
            n = _write_text(stdout or io.StringIO(), kind, cols, table.rows())
        elif kind is ExportFormat.PARQUET:
            types = table.arrow_types()
            dropped = [c for c in cols if c not in types]
            cols = [c for c in cols if c in types]
            with atomic_path(path, policy, checked=True) as tmp:
                n = _write_parquet(tmp, table.columns, table.rows(), types, dropped)
        else:
            with atomic_open(path, policy, newline="", checked=True) as fh:
                n = _write_text(fh, kind, cols, table.rows())
    return {"rows": n, "columns": list(cols), "out": str(path) if path is not None else None,
            "null_columns": dropped}


def _export_mcap(url: str, run_id: int | None, out: str | Path | None, *, automaton: str | None,
                 abstraction: str | None, spec_hash: str | None, all_fluents: bool, force: bool,
                 lock_timeout: float | None) -> dict[str, Any]:
    """``export --format mcap``: one run, to a file (:mod:`roll_cli.stages.export_mcap`)."""
    from roll_cli.stages import export_mcap
    from roll_cli.stages.session import output_policy

    if automaton is not None or abstraction is not None or spec_hash is not None:
        raise RollError("--format mcap exports a whole run: give --run ID without --automaton, --abstraction "
                        "or --spec-hash")
    if run_id is None:
        raise RollError("--format mcap needs --run ID (roll store runs lists the runs)")
    if out is None:
        raise RollError("--format mcap needs --out FILE (MCAP is a binary file)")
    policy = output_policy(force, url)
    with _opened(url, lock_timeout=lock_timeout) as s:
        return export_mcap.export_run(s, run_id, out, policy, all_fluents=all_fluents).to_json()


@dataclass(slots=True)
class _Table:
    """Rows to export: their columns, a way to read them (again), and the Arrow type of
    each column (a column that is null in every row has none: it is left out)."""

    columns: list[str]
    rows: Any  # () -> Iterator[Sequence[Any]]
    arrow_types: Any  # () -> dict[str, pa.DataType]


def _automaton_table(s: ExperienceStore, url: str, automaton: str, spec_hash: str | None) -> _Table:
    cols, rows = s.iter_flat(automaton, spec_hash=spec_hash)
    first = next(rows, None)
    if first is None:
        raise StoreError(f"no experiences of automaton {automaton!r} in {url}")
    stream = itertools.chain((first,), rows)
    return _Table(list(cols), lambda: stream, lambda: _parquet_types(s, automaton, spec_hash, cols))


#: The leading columns of an abstraction's export.
ABSTRACT_META = ("source_id", "seq", "collected_at", "abstracted_at")


def _abstraction_table(s: ExperienceStore, url: str, name: str, version: str | None) -> _Table:
    """An abstraction version's stored rows. The feature columns and their kinds are
    found by a first streamed pass over the rows; a second pass writes them."""
    versions = s.abstraction_hashes(name)
    if not versions:
        known = ", ".join(s.abstraction_names()) or "none"
        raise StoreError(f"no rows of abstraction {name!r} in {url} (abstractions with rows: {known}; "
                         "run roll abstract first)")
    if version is None:
        content_hash = versions[0][0]
    else:
        hits = [h for h, _n in versions if h.startswith(version)]
        if len(hits) != 1:
            listed = ", ".join(h[:12] for h, _n in versions)
            raise StoreError(f"abstraction {name!r} has {'no' if not hits else 'more than one'} version "
                             f"{version!r} (its versions: {listed})")
        content_hash = hits[0]
    kinds: dict[str, set[str]] = {}
    for _src, _seq, feats, _at in s.iter_abstract_rows(name, content_hash):
        for k, v in feats.items():
            if k != _COLLECTED_KEY:
                kinds.setdefault(k, set()).add(_feature_kind(v))
    features = list(kinds)
    columns = [*ABSTRACT_META, *features]

    def rows() -> Iterator[tuple[Any, ...]]:
        for src, seq, feats, at in s.iter_abstract_rows(name, content_hash):
            collected = _timestamp(feats.get(_COLLECTED_KEY)) or at
            yield (src, seq, collected, at, *(_feature_value(feats.get(f)) for f in features))

    def types() -> dict[str, Any]:
        import pyarrow as pa

        out: dict[str, Any] = {"source_id": pa.int64(), "seq": pa.int64(),
                               "collected_at": pa.timestamp("us", tz="UTC"),
                               "abstracted_at": pa.timestamp("us", tz="UTC")}
        for f in features:
            t = _arrow_type(kinds[f])
            if t is not None:
                out[f] = t
        return out

    return _Table(columns, rows, types)


#: The key of a source row's collection time in stored abstract features
#: (:data:`roll_cli.stages.abstract.COLLECTED_KEY`).
_COLLECTED_KEY = "@collected_at"


def _timestamp(v: Any) -> datetime | None:
    if isinstance(v, str):
        try:
            return datetime.fromisoformat(v)
        except ValueError:
            return None
    return None


def _feature_kind(v: Any) -> str:
    """The stored value kind (:class:`roll_cli.core.values.ValueKind`) of an abstract
    feature's JSON value; ``int`` for integral numbers (kept ``int64`` when all are)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "int" if -(2**63) <= v < 2**63 else "json"
    if isinstance(v, float):
        return "num"
    if isinstance(v, str):
        return "str"
    if isinstance(v, dict) and set(v) <= {"x", "y", "z", "yaw"} and {"x", "y"} <= set(v) and all(
            isinstance(c, int | float) and not isinstance(c, bool) for c in v.values()):
        return "pose"
    return "json"


def _feature_value(v: Any) -> Any:
    if isinstance(v, dict) and _feature_kind(v) == "pose":
        return Pose(float(v["x"]), float(v["y"]), float(v.get("z", 0.0)), float(v.get("yaw", 0.0)))
    return v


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
