"""Shared fixtures: real SQLite files in tmp dirs and a real PostgreSQL schema per test."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest

PG_BASE = os.environ.get("ROLL_TEST_PG", "postgresql+psycopg://postgres@127.0.0.1:5432/test")


def _pg_reachable() -> str | None:
    try:
        import sqlalchemy as sa

        eng = sa.create_engine(PG_BASE, connect_args={"connect_timeout": 3})
        with eng.connect() as c:
            c.execute(sa.text("select 1"))
        eng.dispose()
        return None
    except Exception as exc:  # report why in the skip reason
        return f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"


@pytest.fixture(scope="session")
def pg_available() -> bool:
    why = _pg_reachable()
    if why is None:
        return True
    if os.environ.get("ROLL_REQUIRE_POSTGRES") == "1":
        pytest.fail(f"ROLL_REQUIRE_POSTGRES=1 but PostgreSQL at {PG_BASE} is unreachable: {why}")
    pytest.skip(f"PostgreSQL at {PG_BASE} unreachable ({why}); set ROLL_REQUIRE_POSTGRES=1 to fail instead")
    return False


@pytest.fixture
def pg_url(pg_available: bool) -> Iterator[str]:
    """A SQLAlchemy URL of a fresh, empty PostgreSQL schema, dropped after the test."""
    import sqlalchemy as sa

    schema = f"roll_test_{uuid.uuid4().hex[:12]}"
    eng = sa.create_engine(PG_BASE)
    with eng.begin() as c:
        c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    url = f"{PG_BASE}?options=-csearch_path%3D{schema}"
    try:
        yield url
    finally:
        with eng.begin() as c:
            c.execute(sa.text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        eng.dispose()


@pytest.fixture(params=["sqlite", "postgres"])
def store_url(request: pytest.FixtureRequest, tmp_path) -> str:  # type: ignore[no-untyped-def]
    """Each store test runs against a real SQLite file and a real PostgreSQL schema."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'roll.db'}"
    return request.getfixturevalue("pg_url")
