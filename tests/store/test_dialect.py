"""Issue 14: the SQLite/PostgreSQL differences live in one dialect object, and the
repository is split along its seams with ``ExperienceStore`` still the one class."""

from __future__ import annotations

import re
from pathlib import Path

import roll_cli.store as store_pkg
from roll_cli.store import ExperienceStore, open_store
from roll_cli.store.dialect import PostgresDialect, StoreDialect, dialect_for

STORE = Path(store_pkg.__file__).resolve().parent
PARTS = ("base.py", "runs.py", "reads.py", "abstract.py", "model_store.py", "admin.py", "opening.py",
         "repository.py", "migrate.py")


def test_the_store_has_one_dialect_object_per_backend(store_url: str) -> None:
    with open_store(store_url) as s:
        d = s._dialect
        assert isinstance(d, StoreDialect)
        assert isinstance(d, PostgresDialect) == (s.backend == "postgresql")
        assert d.name == s.backend and d.recheck_catalog == (s.backend == "postgresql")
    assert dialect_for("sqlite") is not dialect_for("sqlite")  # one per store, no module singleton


def test_no_backend_branch_is_left_outside_the_dialect() -> None:
    branch = re.compile(r"""dialect\.name\s*==|backend\s*==\s*["']postgresql|["']postgresql["']\s*:""")
    for name in PARTS:
        text = (STORE / name).read_text()
        assert not branch.search(text), f"{name} branches on the backend"
    joins = sum((STORE / n).read_text().count("experiences.join(specs") for n in PARTS)
    assert joins == 1  # the experience/spec join is written once (base.EXP_WITH_SPEC)


def test_repository_parts_stay_small_and_the_class_is_whole() -> None:
    for name in PARTS:
        assert len((STORE / name).read_text().splitlines()) < 500, name
    for method in ("begin_run", "finish_run", "runs", "tasks", "register_spec", "experiences", "iter_flat",
                   "write_abstract_rows", "count_abstract_rows", "save_model", "latest_model_version",
                   "change_token", "model_versions", "prune", "prune_models", "drop_task_trees", "stats",
                   "pose_track", "close", "revision"):
        assert callable(getattr(ExperienceStore, method)), method
    from roll_cli.store import repository

    assert repository.open_store is store_pkg.open_store  # the old import path still works
