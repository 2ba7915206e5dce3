"""Column types shared by the schema and the migrations."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Any

import sqlalchemy as sa
from sqlalchemy.types import TypeDecorator

from roll_cli.core.values import strict_json

#: Primary keys: BIGINT on PostgreSQL (BIGSERIAL), INTEGER on SQLite (a rowid alias, so
#: AUTOINCREMENT works).
Id = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


class UTCDateTime(TypeDecorator[datetime]):
    """A wall timestamp, stored as naive UTC and returned as an aware UTC datetime.

    Naive datetimes given to it are taken to be UTC already.
    """

    impl = sa.DateTime(timezone=False)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        """Convert to naive UTC."""
        if value is None:
            return None
        if value.tzinfo is not None:
            value = value.astimezone(UTC).replace(tzinfo=None)
        return value

    def process_result_value(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        """Attach the UTC zone."""
        if value is None:
            return None
        return value.replace(tzinfo=UTC)


class JSONText(TypeDecorator[Any]):
    """Plain data as strict JSON text (the same on SQLite and PostgreSQL); a non-finite
    number is stored as "inf", "-inf" or "nan" (:func:`~roll_cli.core.values.strict_json`)."""

    impl = sa.Text()
    cache_ok = True

    def process_bind_param(self, value: Any, dialect: sa.Dialect) -> str | None:
        """Serialize (poses and enums become plain data)."""
        if value is None:
            return None
        return strict_json(value)

    def process_result_value(self, value: str | None, dialect: sa.Dialect) -> Any:
        """Parse."""
        if value is None:
            return None
        return json.loads(value)
