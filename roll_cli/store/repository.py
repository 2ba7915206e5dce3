"""The experience store: one typed repository over the SQL schema, made of parts.

:class:`ExperienceStore` is the one class users see. Its methods live in parts along
the store's seams, each a mixin over :class:`~roll_cli.store.base.StoreBase` (the
engine, the dialect, the transactions):

- :mod:`~roll_cli.store.runs`: runs, task trees, specs (the write path of a run);
- :mod:`~roll_cli.store.reads`: experiences, their data and the flat table;
- :mod:`~roll_cli.store.abstract`: abstract rows and watermarks;
- :mod:`~roll_cli.store.model_store`: models and evaluations;
- :mod:`~roll_cli.store.admin`: retention and counts;
- :mod:`~roll_cli.store.campaigns`: campaigns and their exactly-once runs;
- :mod:`~roll_cli.store.opening`: :func:`open_store`.

What differs between SQLite and PostgreSQL is in :mod:`~roll_cli.store.dialect`.

All writes are batched (SQLAlchemy Core ``insert`` with a list of parameter sets, i.e.
``executemany``), every statement is parameterized, and every write runs in one
transaction. See ``docs/store-api.md`` for the contract and ``docs/store.md`` for the
decisions behind it.
"""

from __future__ import annotations

from roll_cli.store.abstract import AbstractPart
from roll_cli.store.admin import AdminPart
from roll_cli.store.base import CHUNK
from roll_cli.store.campaigns import CampaignPart
from roll_cli.store.model_store import ModelPart
from roll_cli.store.reads import FLAT_BATCH, FLAT_META, ExperienceReads
from roll_cli.store.runs import RunsPart

__all__ = ["CHUNK", "FLAT_BATCH", "FLAT_META", "ExperienceStore"]


class ExperienceStore(RunsPart, ExperienceReads, AbstractPart, ModelPart, AdminPart, CampaignPart):
    """Runs, task trees, experiences, abstract rows, models and evaluations in SQL.

    Create it with :func:`~roll_cli.store.opening.open_store`. It holds a SQLAlchemy
    engine (a connection pool); use it as a context manager or call :meth:`close`.
    """

    def __enter__(self) -> ExperienceStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def __getattr__(name: str) -> object:
    """``open_store`` still importable from here (it lives in :mod:`roll_cli.store.opening`)."""
    if name == "open_store":
        from roll_cli.store.opening import open_store

        return open_store
    raise AttributeError(name)
