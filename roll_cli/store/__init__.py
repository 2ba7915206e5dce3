"""The SQL experience store (SQLite and PostgreSQL, one schema, Alembic migrations).

Only :mod:`roll_cli.stages` opens a store. See ``docs/store-api.md``.
"""

from roll_cli.store.opening import open_store
from roll_cli.store.repository import FLAT_META, ExperienceStore
from roll_cli.store.rows import AbstractRow, EvaluationRow, ModelRow, RunRow, StoredExperience, StoreStats

__all__ = [
    "FLAT_META",
    "AbstractRow",
    "EvaluationRow",
    "ExperienceStore",
    "ModelRow",
    "RunRow",
    "StoreStats",
    "StoredExperience",
    "open_store",
]
