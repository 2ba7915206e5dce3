"""``roll abstract``: bring an abstraction (and the chain below it) up to date in the store.

Incremental: each link keeps a watermark (the highest source id it processed) per
version, and only newer source rows are read, decoded and transformed; the stored total
is counted in the store (:func:`count_rows`), so an update costs O(new rows). A changed
spec, or a changed source
version below it, is a new content hash: a new version that starts from scratch and never
mixes with the old rows.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from roll_cli.abstraction import (
    Abstraction,
    AbstractionSpec,
    RawSource,
    SourceRow,
    compile_chain,
    load_chain,
    row_from_stored,
)

if TYPE_CHECKING:
    from roll_cli.store import ExperienceStore


class SpecVersions(Protocol):
    """What compiling an abstraction needs of a store: the spec versions an automaton
    has experiences of. An :class:`~roll_cli.store.ExperienceStore`, or a stand-in
    without one (``roll spec validate`` checks a chain with no store)."""

    def spec_hashes(self, automaton: str) -> list[tuple[str, int]]:
        """(content hash, count) of the automaton's spec versions, newest first."""
        ...

#: Key under which an abstract row keeps its source's collection time (the store stamps
#: abstract rows with the time they were written; recency weighting needs the time the
#: experience was collected). Not an identifier, so it can never clash with a feature.
COLLECTED_KEY = "@collected_at"
#: Raw spec hash used while no raw experience of an unpinned automaton exists.
NO_RAW = "no-raw-experience"
#: Raw spec hash of a chain compiled only to check it (its version is never used).
UNCHECKED_RAW = "unchecked-raw-version"


@dataclass(frozen=True, slots=True)
class AbstractResult:
    """What ``roll abstract`` did for one link of the chain.

    Attributes:
        name: The abstraction.
        content_hash: Its version.
        source: What it reads (``experience:navigation`` or ``abstraction:navigation``).
        source_hash: The version of what it reads.
        lineage: Content hashes from the raw spec up to this one.
        processed: New source rows transformed in this call.
        written: New abstract rows stored.
        filtered: Source rows dropped by a filter (or without a child to join).
        skipped: Source rows whose expressions failed (e.g. a run that was cut off).
        errors: The first error messages of skipped rows.
        total: Rows of this version in the store after the call.
        watermark: Highest source id processed.
        features: The feature names.
        below: Results of the links below, bottom first.
    """

    name: str
    content_hash: str
    source: str
    source_hash: str
    lineage: tuple[str, ...]
    processed: int
    written: int
    filtered: int
    skipped: int
    errors: tuple[str, ...]
    total: int
    watermark: int | None
    features: tuple[str, ...]
    below: tuple[AbstractResult, ...] = field(default_factory=tuple)

    def to_json(self) -> dict[str, Any]:
        """Plain data for ``--json`` and the CLI table."""
        return {
            "name": self.name, "version": self.content_hash[:12], "content_hash": self.content_hash,
            "source": self.source, "source_hash": self.source_hash, "processed": self.processed,
            "written": self.written, "filtered": self.filtered, "skipped": self.skipped,
            "errors": list(self.errors), "total_rows": self.total, "watermark": self.watermark,
            "features": list(self.features), "lineage": list(self.lineage),
            "below": [b.to_json() for b in self.below],
        }


def raw_spec_hash(store: SpecVersions, spec: AbstractionSpec) -> str:
    """The raw (collect) spec version the chain's first link reads: the pinned collect
    spec's content hash, else the version of the newest stored activation."""
    src = spec.source
    assert isinstance(src, RawSource)
    if src.collect is not None:
        from roll_cli.automata import load_experience_spec

        return load_experience_spec(src.collect).content_hash
    hashes = store.spec_hashes(src.automaton)
    return hashes[0][0] if hashes else NO_RAW


def compile_on_store(store: SpecVersions, spec_file: str | Path) -> Abstraction:
    """Load an abstraction's chain and compile it against the raw spec version it reads."""
    chain = load_chain(spec_file)
    return compile_chain(chain, raw_spec_hash(store, chain[0]))


def _plans(store: ExperienceStore, run_ids: set[int]) -> dict[int, str]:
    out: dict[int, str] = {}
    for rid in run_ids:
        out[rid] = store.run(rid).plan
    return out


def _abstract_source_rows(store: ExperienceStore, a: Abstraction, after: int | None) -> list[SourceRow]:
    parent = a.parent
    assert parent is not None
    stored = store.abstract_rows(parent.name, parent.content_hash, after_source=after)
    return parent.source_rows((r.source_id, _strip(r.features), _collected(r)) for r in stored)


def _strip(features: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in features.items() if k != COLLECTED_KEY}


def _collected(row: Any) -> datetime | None:
    at = row.features.get(COLLECTED_KEY)
    if isinstance(at, str):
        try:
            return datetime.fromisoformat(at)
        except ValueError:
            pass
    return row.collected_at


def stored_rows(store: ExperienceStore, a: Abstraction) -> list[tuple[int, dict[str, Any], datetime | None]]:
    """All stored rows of an abstraction version as (source id, features, collection time)."""
    return [(r.source_id, _strip(r.features), _collected(r)) for r in store.abstract_rows(a.name, a.content_hash)]


def version_text(text: str, file: str, lineage: tuple[str, ...]) -> str:
    """A spec's text as registered in the store: the file's text after comment lines
    naming the file and the lineage (still valid YAML)."""
    return f"# file: {file}\n# lineage: {' '.join(lineage)}\n{text}"


def update(store: ExperienceStore, a: Abstraction) -> AbstractResult:
    """Bring ``a`` and every link below it up to date; only new source rows are processed.
    Each version is registered in the store's specs (kind ``abstraction``) with its lineage."""
    store.register_spec("abstraction", a.name, a.content_hash, version_text(a.spec.text, a.spec.file, a.lineage))
    below: tuple[AbstractResult, ...] = ()
    if a.parent is not None:
        b = update(store, a.parent)
        below = (*b.below, b)
    wm = store.abstract_watermark(a.name, a.content_hash)
    if a.parent is None:
        src = a.spec.source
        assert isinstance(src, RawSource)
        raw_hash = a.lineage[0]
        stored = ([] if raw_hash == NO_RAW else
                  store.experiences(src.automaton, spec_hash=raw_hash, after_id=wm, with_children=True))
        plans = _plans(store, {e.run_id for e in stored})
        rows = [row_from_stored(e, plans.get(e.run_id)) for e in stored]
        source, source_hash = f"experience:{src.automaton}", raw_hash
        top = max((e.id for e in stored), default=None)
    else:
        rows = _abstract_source_rows(store, a, wm)
        source, source_hash = f"abstraction:{a.parent.name}", a.parent.content_hash
        top = max((r.id for r in rows), default=None)
    res = a.apply(rows)
    payload = []
    for r in res.rows:
        feats = dict(r.features)
        if r.collected_at is not None:
            feats[COLLECTED_KEY] = r.collected_at.isoformat()
        payload.append((r.source_id, feats))
    written = store.write_abstract_rows(a.name, a.content_hash, payload, watermark=top) if (payload or top) else 0
    return AbstractResult(
        name=a.name, content_hash=a.content_hash, source=source, source_hash=source_hash, lineage=a.lineage,
        processed=res.seen, written=written, filtered=res.filtered, skipped=res.skipped, errors=tuple(res.errors),
        total=count_rows(store, a), watermark=store.abstract_watermark(a.name, a.content_hash),
        features=a.feature_names, below=below)


def count_rows(store: ExperienceStore, a: Abstraction) -> int:
    """The stored rows of an abstraction version: a ``COUNT(*)`` in the store; no row is
    read or decoded."""
    return store.count_abstract_rows(a.name, a.content_hash)


def abstract(spec: str | Path, store_url: str, *, lock_timeout: float | None = None) -> AbstractResult:
    """``roll abstract --spec FILE``: update an abstraction chain incrementally.

    Args:
        spec: The abstraction spec file.
        store_url: The store (SQLite path or SQLAlchemy URL); created if missing.

    Returns:
        What was done for the named abstraction (the links below in ``below``).

    Raises:
        SpecError: a bad spec anywhere in the chain. StoreError: a bad store.
    """
    from roll_cli.stages.session import open_for_writing

    # Everything that can be checked without the store (schemas, references, inputs
    # against the collect spec, every expression) is checked before the store is opened
    # or created: a bad spec leaves no new store file behind.
    chain = load_chain(spec)
    compile_chain(chain, UNCHECKED_RAW)
    with open_for_writing(store_url, lock_timeout=lock_timeout) as store:
        a = compile_chain(chain, raw_spec_hash(store, chain[0]))
        return update(store, a)
