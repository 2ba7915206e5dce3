"""The change token moves exactly when a saved model becomes visible: a save that is
written but not yet committed must not move it (else the learned function caches the
moved token with the old version and misses the new model after the commit).

Regression: on PostgreSQL the token was the models' id sequence, which a save advances at
its INSERT, before it commits."""

from __future__ import annotations

from datetime import UTC, datetime

import sqlalchemy as sa

from roll_cli.store import open_store
from roll_cli.store.schema import models


def _row(version: int) -> dict[str, object]:
    return {"name": "m", "version": version, "spec_hash": "s", "code_hash": "c", "metrics": {}, "trained_on": [],
            "meta": {"code_hash": "c"}, "created_at": datetime.now(UTC), "blob": b"x"}


def test_an_uncommitted_save_does_not_move_the_token(store_url: str) -> None:
    with open_store(store_url) as store:
        with store.engine.begin() as conn:  # rows as save_model writes them (its blob checks aside)
            conn.execute(sa.insert(models).values(**_row(1)))
        before = store.change_token()
        assert store.latest_model_version("m", "c") == 1
        with store.engine.connect() as other:
            tx = other.begin()
            other.execute(sa.insert(models).values(**_row(2)))  # written, not committed
            during = store.change_token()
            seen = store.latest_model_version("m", "c")
            tx.commit()
        after = store.change_token()
        assert seen == 1  # not visible yet
        # a caller that cached (during, seen) must be told that something changed
        assert after != during, "the token moved before the commit and not after it"
        assert store.latest_model_version("m", "c") == 2
        assert before != after
