"""Models (skops blobs with their metrics, lineage and metadata, by name and version)
and evaluations; the cheap questions a learned function asks before each call
(:meth:`ModelPart.change_token`, :meth:`ModelPart.latest_model_version`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import sqlalchemy as sa

from roll_cli.core.errors import StoreError
from roll_cli.store.base import StoreBase, driver_errors, now
from roll_cli.store.dialect import ModelProbe
from roll_cli.store.rows import EvaluationRow, ModelRow
from roll_cli.store.schema import evaluations, model_pins, models

_ZIP_MAGIC = b"PK\x03\x04"


def _code_hash(meta: Mapping[str, Any]) -> str | None:
    code = meta.get("code_hash")
    return code if isinstance(code, str) else None


@dataclass(frozen=True, slots=True)
class ModelInfo:
    """One model version without its blob and training ids (what the registry lists).

    Attributes:
        name: The learning problem.
        version: The version (1 for the first).
        spec_hash: The problem's version (spec content and experience version).
        code_hash: What its inputs mean (``None``: stored without one).
        metrics: Cross-validated metrics and ``n_train`` (training rows).
        meta: The learner, its parameters, the features, the lineage (see ``roll learn``).
        created_at: When it was trained (stored).
    """

    name: str
    version: int
    spec_hash: str
    code_hash: str | None
    metrics: dict[str, Any]
    meta: dict[str, Any]
    created_at: datetime


class ModelPart(StoreBase):
    """Models and evaluations (part of ``ExperienceStore``)."""

    def save_model(self, name: str, spec_hash: str, blob: bytes, metrics: Mapping[str, Any],
                   trained_on: Sequence[int], meta: Mapping[str, Any]) -> int:
        """Store a new version of a model (skops bytes). ``meta["code_hash"]`` (what
        the model's inputs mean) is also kept as a column, for :meth:`latest_model_version`.

        Returns:
            The new version number (1 for the first).

        Raises:
            StoreError: ``blob`` is not skops bytes (a zip archive), e.g. a pickle.
        """
        if not isinstance(blob, bytes | bytearray | memoryview) or not bytes(blob[:4]) == _ZIP_MAGIC:
            raise StoreError(f"model {name!r}: refusing to store a blob that is not skops bytes "
                             "(models are stored with skops, never pickle)")
        for _ in range(5):
            try:
                with self._write(raise_integrity=True) as conn:
                    top = conn.execute(sa.select(sa.func.max(models.c.version)).where(models.c.name == name)).scalar()
                    version = int(top or 0) + 1
                    conn.execute(models.insert().values(
                        name=name, version=version, spec_hash=spec_hash, code_hash=_code_hash(meta), blob=bytes(blob),
                        metrics=dict(metrics), trained_on=[int(i) for i in trained_on], meta=dict(meta),
                        created_at=now()))
                return version
            except sa.exc.IntegrityError:
                continue  # a concurrent writer took this version number
        raise StoreError(f"store {self.url}: could not allocate a version for model {name!r}")

    def latest_model(self, name: str) -> ModelRow | None:
        """The newest version of a model, ``None`` if there is none."""
        with self._read() as conn:
            r = conn.execute(sa.select(models).where(models.c.name == name)
                             .order_by(models.c.version.desc()).limit(1)).first()
        return None if r is None else _model_row(r)

    def model_versions(self, name: str) -> list[tuple[int, dict[str, Any]]]:
        """(version, meta) of every version of a model, newest first, without the blobs:
        the cheap question a learned function asks before each call."""
        with self._read() as conn:
            rows = conn.execute(sa.select(models.c.version, models.c.meta).where(models.c.name == name)
                                .order_by(models.c.version.desc())).all()
        return [(int(v), dict(m or {})) for v, m in rows]

    def latest_model_version(self, name: str, code_hash: str) -> int | None:
        """The newest version of model ``name`` whose code hash is ``code_hash``
        (``meta["code_hash"]``), ``None`` if there is none: one lookup in the covering
        index ``(name, code_hash, version)``; no blob is read and no JSON decoded. Asked
        on the connection of :meth:`change_token` (one statement, no SQLAlchemy
        transaction: tens of microseconds)."""
        probe = self._model_probe()
        if probe is None:  # an in-memory store: through the pool
            with self._read() as conn:
                v = conn.execute(sa.select(sa.func.max(models.c.version)).where(
                    models.c.name == name, models.c.code_hash == code_hash)).scalar()
            return None if v is None else int(v)
        try:
            return probe.latest_version(name, code_hash)
        except driver_errors() as exc:
            raise self._fail(exc) from None

    def change_token(self) -> int:
        """A number that differs from the one the previous call returned whenever a
        model may have been stored since, by this process or any other (it may also
        change when nothing relevant did; it never stays the same across a committed
        model save). Cheap enough to ask before every learned-function call: on SQLite
        ``PRAGMA data_version`` on a connection of its own (a few microseconds; any
        commit changes it), on PostgreSQL the models' id sequence (one round trip).
        See :meth:`~roll_cli.store.dialect.StoreDialect.change_probe`."""
        probe = self._model_probe()
        if probe is None:
            return self._own_writes
        try:
            return probe.token()
        except driver_errors() as exc:
            raise self._fail(exc) from None

    def _model_probe(self) -> ModelProbe | None:
        """The store's probe connection, opened at the first ask; ``None`` for an
        in-memory store."""
        probe = self._probe
        if probe is None:
            try:
                got = self._dialect.change_probe(self.engine)
            except driver_errors() as exc:
                raise self._fail(exc) from None
            probe = self._probe = got if got is not None else False
        return probe if isinstance(probe, ModelProbe) else None

    def model(self, name: str, version: int) -> ModelRow:
        """One model version; :class:`StoreError` if there is none."""
        with self._read() as conn:
            r = conn.execute(sa.select(models).where(models.c.name == name, models.c.version == int(version))).first()
        if r is None:
            raise StoreError(f"store {self.url}: no model {name!r} version {version}")
        return _model_row(r)

    def models(self, name: str | None = None) -> list[ModelRow]:
        """Model versions, newest first."""
        q = sa.select(models).order_by(models.c.id.desc())
        if name is not None:
            q = q.where(models.c.name == name)
        with self._read() as conn:
            return [_model_row(r) for r in conn.execute(q)]

    def model_infos(self, name: str | None = None) -> list[ModelInfo]:
        """Model versions without blobs or training ids (of model ``name``, or all), by
        name and newest version first: one query that reads no blob (the blob is the
        last column, revision 0005)."""
        q = (sa.select(models.c.name, models.c.version, models.c.spec_hash, models.c.code_hash, models.c.metrics,
                       models.c.meta, models.c.created_at)
             .order_by(models.c.name, models.c.version.desc()))
        if name is not None:
            q = q.where(models.c.name == name)
        with self._read() as conn:
            return [ModelInfo(str(r.name), int(r.version), r.spec_hash, r.code_hash, dict(r.metrics or {}),
                              dict(r.meta or {}), r.created_at) for r in conn.execute(q)]

    def save_evaluation(self, name: str, run_id: int | None, rows: Sequence[Mapping[str, Any]],
                        meta: Mapping[str, Any] | None = None) -> int:
        """Store an evaluation's rows (and what it scored, ``meta``); returns its id."""
        with self._write() as conn:
            res = conn.execute(evaluations.insert().values(name=name, run_id=run_id, rows=[dict(r) for r in rows],
                                                           created_at=now(),
                                                           meta=dict(meta) if meta is not None else None))
            return int(res.inserted_primary_key[0])

    def evaluations(self, name: str | None = None) -> list[EvaluationRow]:
        """Stored evaluations, newest first."""
        q = sa.select(evaluations).order_by(evaluations.c.id.desc())
        if name is not None:
            q = q.where(evaluations.c.name == name)
        with self._read() as conn:
            return [EvaluationRow(int(r.id), r.name, r.run_id, r.rows, r.created_at, r.meta or {})
                    for r in conn.execute(q)]

    def pin_model(self, name: str, version: int) -> None:
        """Pin version ``version`` of model ``name``: learned functions that name the
        problem without a version (or ``@pinned``) use it from their next call on, and
        ``roll store prune --models-keep`` keeps it. Pinning an older version is rolling
        back. Re-pinning replaces the pin.

        Raises:
            StoreError: there is no model ``name``, or it has no version ``version``
                (nothing is written then).
        """
        version = int(version)
        for _ in range(10):
            try:
                with self._write(raise_integrity=True) as conn:
                    self._check_version(conn, name, version)
                    self._set_pin(conn, name, version)
                return
            except sa.exc.IntegrityError:
                continue  # a concurrent first pin took this change number (or this name)
        raise StoreError(f"store {self.url}: could not pin model {name!r}")

    def unpin_model(self, name: str) -> bool:
        """Remove the pin of model ``name``; ``False`` if it had none (nothing written).
        Its learned functions use the newest version again from their next call on."""
        for _ in range(10):
            try:
                with self._write(raise_integrity=True) as conn:
                    pinned = conn.execute(sa.select(model_pins.c.version).where(model_pins.c.name == name)
                                          .with_for_update()).first()
                    if pinned is None or pinned.version is None:
                        return False
                    self._set_pin(conn, name, None)
                return True
            except sa.exc.IntegrityError:
                continue
        raise StoreError(f"store {self.url}: could not unpin model {name!r}")

    def pinned_versions(self) -> dict[str, int]:
        """The pinned version of every pinned model, by name."""
        with self._read() as conn:
            rows = conn.execute(sa.select(model_pins.c.name, model_pins.c.version)
                                .where(model_pins.c.version.is_not(None)).order_by(model_pins.c.name)).all()
        return {str(n): int(v) for n, v in rows}

    def pinned_version(self, name: str) -> int | None:
        """The pinned version of model ``name``, ``None`` if it is not pinned: one
        primary-key lookup, asked on the connection of :meth:`change_token` (a learned
        function asks it only when the token moved)."""
        probe = self._model_probe()
        if probe is None:  # an in-memory store: through the pool
            with self._read() as conn:
                v = conn.execute(sa.select(model_pins.c.version).where(model_pins.c.name == name)).scalar()
            return None if v is None else int(v)
        try:
            return probe.pinned_version(name)
        except driver_errors() as exc:
            raise self._fail(exc) from None

    def pins(self) -> dict[str, tuple[int, datetime]]:
        """(version, when pinned) of every pinned model, by name."""
        with self._read() as conn:
            rows = conn.execute(sa.select(model_pins.c.name, model_pins.c.version, model_pins.c.pinned_at)
                                .where(model_pins.c.version.is_not(None)).order_by(model_pins.c.name)).all()
        return {str(n): (int(v), at) for n, v, at in rows}

    def model_code_hash(self, name: str, version: int) -> str | None:
        """The code hash one model version was trained with (``""`` for a version stored
        without one); ``None``: there is no such version. One unique-index lookup."""
        with self._read() as conn:
            row = conn.execute(sa.select(models.c.code_hash).where(models.c.name == name,
                                                                   models.c.version == int(version))).first()
        return None if row is None else (row.code_hash or "")

    def _check_version(self, conn: sa.Connection, name: str, version: int) -> None:
        # FOR SHARE (PostgreSQL; nothing on SQLite, whose write transaction is exclusive): a prune
        # that would delete this version waits for the pin's commit, then sees the pin
        got = conn.execute(sa.select(models.c.version).where(models.c.name == name, models.c.version == version)
                           .with_for_update(read=True)).first()
        if got is not None:
            return
        known = [int(v) for v in conn.execute(sa.select(models.c.version).where(models.c.name == name)
                                              .order_by(models.c.version)).scalars()]
        if not known:
            raise StoreError(f"no model {name!r} in store {self.url}")
        shown = f"{known[0]}-{known[-1]}" if len(known) > 3 else ", ".join(map(str, known))
        raise StoreError(f"model {name!r} has no version {version} (stored: {shown})")

    @staticmethod
    def _set_pin(conn: sa.Connection, name: str, version: int | None) -> None:
        """Write the pin row with the next change number, ``max(change) + 1``, so that the
        committed maximum grows with every pin and unpin (the change token's part).

        Concurrent pins are ordered: the existing pin rows are locked first (``FOR
        UPDATE`` on PostgreSQL, one row per problem; SQLite's write transaction is
        ``BEGIN IMMEDIATE`` already), so the maximum is read after any other pin
        committed; pins of an empty table, which lock nothing, collide on the unique
        index or the primary key (or find the row's number already taken), and the
        losers retry."""
        conn.execute(sa.select(model_pins.c.name).with_for_update()).all()
        top = conn.execute(sa.select(sa.func.max(model_pins.c.change))).scalar()
        change = int(top or 0) + 1
        values = {"version": version, "pinned_at": now(), "change": change}
        # `change < new`: a row a concurrent first pin committed since the lock above (which
        # then locked nothing) is not overwritten with the same number; the INSERT then
        # fails on the primary key and the pin retries with the new maximum
        done = conn.execute(model_pins.update().where(model_pins.c.name == name, model_pins.c.change < change)
                            .values(**values))
        if not done.rowcount:
            conn.execute(model_pins.insert().values(name=name, **values))


def _model_row(r: sa.Row[Any]) -> ModelRow:
    return ModelRow(id=int(r.id), name=r.name, version=int(r.version), spec_hash=r.spec_hash, blob=bytes(r.blob),
                    metrics=r.metrics or {}, trained_on=tuple(r.trained_on or ()), meta=r.meta or {},
                    created_at=r.created_at)
