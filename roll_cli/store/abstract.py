"""Abstract rows: the features an abstraction computed from stored experiences, kept
per abstraction version (content hash) with a watermark for incremental runs."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from datetime import datetime
from typing import Any

import sqlalchemy as sa

from roll_cli.store.base import StoreBase, chunks
from roll_cli.store.base import now as _now
from roll_cli.store.reads import FLAT_BATCH
from roll_cli.store.rows import AbstractRow
from roll_cli.store.schema import abstract_rows, abstract_state


class AbstractPart(StoreBase):
    """Abstract rows and watermarks (part of ``ExperienceStore``)."""

    def write_abstract_rows(self, abstraction: str, content_hash: str,
                            rows: Sequence[tuple[int, Mapping[str, Any]]], watermark: int | None = None) -> int:
        """Store rows of an abstraction; rows of already stored sources are skipped.

        Returns:
            The number of rows written.
        """
        rows = list(rows)
        now = _now()
        written = 0
        with self._write() as conn:
            sources = sorted({int(s) for s, _ in rows})
            existing: set[int] = set()
            for chunk in chunks(sources):
                existing.update(int(s) for s in conn.execute(
                    sa.select(abstract_rows.c.source_id).distinct().where(
                        abstract_rows.c.abstraction == abstraction, abstract_rows.c.content_hash == content_hash,
                        abstract_rows.c.source_id.in_(chunk))).scalars())
            seqs: dict[int, int] = defaultdict(int)
            params = []
            for s, feats in rows:
                s = int(s)
                if s in existing:
                    continue
                params.append({"abstraction": abstraction, "content_hash": content_hash, "source_id": s,
                               "seq": seqs[s], "features": dict(feats), "collected_at": now})
                seqs[s] += 1
            if params:
                conn.execute(abstract_rows.insert(), params)
                written = len(params)
            mark = max([*sources, *([int(watermark)] if watermark is not None else [])], default=None)
            if mark is not None:
                ins = self._dialect.insert()(abstract_state).values(abstraction=abstraction,
                                                                   content_hash=content_hash, watermark=mark)
                conn.execute(ins.on_conflict_do_update(
                    index_elements=[abstract_state.c.abstraction, abstract_state.c.content_hash],
                    set_={"watermark": sa.case((abstract_state.c.watermark > ins.excluded.watermark,
                                                abstract_state.c.watermark), else_=ins.excluded.watermark)}))
        return written

    def abstract_rows(self, abstraction: str, content_hash: str, after_source: int | None = None) -> list[AbstractRow]:
        """Stored rows of an abstraction version, by source id."""
        with self._read() as conn:
            q = (sa.select(abstract_rows.c.source_id, abstract_rows.c.features, abstract_rows.c.collected_at)
                 .where(abstract_rows.c.abstraction == abstraction, abstract_rows.c.content_hash == content_hash))
            if after_source is not None:
                q = q.where(abstract_rows.c.source_id > int(after_source))
            rows = conn.execute(q.order_by(abstract_rows.c.source_id, abstract_rows.c.seq)).all()
        return [AbstractRow(int(s), f, c) for s, f, c in rows]

    def abstract_watermark(self, abstraction: str, content_hash: str) -> int | None:
        """The highest source id processed by an abstraction version, ``None`` if none."""
        with self._read() as conn:
            a = conn.execute(sa.select(abstract_state.c.watermark).where(
                abstract_state.c.abstraction == abstraction, abstract_state.c.content_hash == content_hash)).scalar()
            b = conn.execute(sa.select(sa.func.max(abstract_rows.c.source_id)).where(
                abstract_rows.c.abstraction == abstraction, abstract_rows.c.content_hash == content_hash)).scalar()
        got = [int(x) for x in (a, b) if x is not None]
        return max(got) if got else None

    def count_abstract_rows(self, abstraction: str, content_hash: str) -> int:
        """The number of stored rows of an abstraction version: one ``COUNT(*)`` over the
        ``(abstraction, content_hash, ...)`` index, no row read or decoded."""
        with self._read() as conn:
            return int(conn.execute(sa.select(sa.func.count()).select_from(abstract_rows).where(
                abstract_rows.c.abstraction == abstraction,
                abstract_rows.c.content_hash == content_hash)).scalar_one())

    def abstraction_hashes(self, abstraction: str) -> list[tuple[str, int]]:
        """The versions an abstraction has stored rows of: (content hash, rows), newest
        (last written) first."""
        with self._read() as conn:
            q = (sa.select(abstract_rows.c.content_hash, sa.func.count(), sa.func.max(abstract_rows.c.id).label("last"))
                 .where(abstract_rows.c.abstraction == abstraction).group_by(abstract_rows.c.content_hash)
                 .order_by(sa.desc("last")))
            return [(str(h), int(n)) for h, n, _ in conn.execute(q)]

    def abstraction_names(self) -> list[str]:
        """The abstractions that have stored rows, by name."""
        with self._read() as conn:
            q = sa.select(abstract_rows.c.abstraction).distinct().order_by(abstract_rows.c.abstraction)
            return [str(n) for n in conn.execute(q).scalars()]

    def iter_abstract_rows(self, abstraction: str, content_hash: str,
                           batch: int = FLAT_BATCH) -> Iterator[tuple[int, int, dict[str, Any], datetime]]:
        """The stored rows of an abstraction version as (source id, seq, features, time
        written), by source id and seq, read ``batch`` rows at a time (each batch in its
        own read transaction: memory stays flat however many rows there are)."""
        last: tuple[int, int] | None = None
        while True:
            with self._read() as conn:
                q = (sa.select(abstract_rows.c.source_id, abstract_rows.c.seq, abstract_rows.c.features,
                               abstract_rows.c.collected_at)
                     .where(abstract_rows.c.abstraction == abstraction, abstract_rows.c.content_hash == content_hash))
                if last is not None:
                    q = q.where(sa.tuple_(abstract_rows.c.source_id, abstract_rows.c.seq) > sa.tuple_(*last))
                got = conn.execute(q.order_by(abstract_rows.c.source_id, abstract_rows.c.seq).limit(int(batch))).all()
            if not got:
                return
            for s, q_seq, f, c in got:
                yield int(s), int(q_seq), f, c
            last = (int(got[-1][0]), int(got[-1][1]))
