"""Pins in the store (revision 0008), on a real SQLite file and a real PostgreSQL schema:
pin, unpin, rollback, the refusals that write nothing, the change token that a warm
learned-function call asks (it must move on a pin and an unpin), and prune keeping a
pinned version."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa

from roll_cli.core.errors import StoreError
from roll_cli.store import open_store
from roll_cli.store.schema import model_pins
from tests.models.common import train_versions, write_specs


def _pin_rows(url: str) -> list[tuple[Any, ...]]:
    with open_store(url) as s, s.engine.connect() as c:
        return [tuple(r) for r in c.execute(sa.select(model_pins).order_by(model_pins.c.name))]


def test_pin_unpin_and_rollback(store_url: str, tmp_path: Path) -> None:
    spec = write_specs(tmp_path)
    assert train_versions(store_url, spec, 3) == [1, 2, 3]
    with open_store(store_url) as s:
        assert s.pinned_versions() == {} and s.pinned_version("nav_time") is None
        s.pin_model("nav_time", 3)
        assert s.pinned_versions() == {"nav_time": 3}
        s.pin_model("nav_time", 1)  # rolling back is pinning an older version
        assert s.pinned_versions() == {"nav_time": 1} and s.pinned_version("nav_time") == 1
        version, at = s.pins()["nav_time"]
        assert version == 1 and at.tzinfo is not None
        assert s.unpin_model("nav_time") is True
        assert s.pinned_versions() == {} and s.pins() == {}
        assert s.unpin_model("nav_time") is False  # not pinned: nothing to do
        assert s.model_code_hash("nav_time", 2) == s.model("nav_time", 2).meta["code_hash"]
        assert s.model_code_hash("nav_time", 9) is None


def test_pinning_what_does_not_exist_writes_nothing(store_url: str, tmp_path: Path) -> None:
    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 2)
    with open_store(store_url) as s:
        s.pin_model("nav_time", 2)
    before = _pin_rows(store_url)
    with open_store(store_url) as s:
        with pytest.raises(StoreError, match=r"model 'nav_time' has no version 7 \(stored: 1, 2\)"):
            s.pin_model("nav_time", 7)
        with pytest.raises(StoreError, match="no model 'other'"):
            s.pin_model("other", 1)
        assert s.unpin_model("other") is False
    assert _pin_rows(store_url) == before  # the pin row, its time and change number unchanged


def test_change_token_moves_on_pin_and_unpin(store_url: str, tmp_path: Path) -> None:
    """The token a warm learned-function call compares: a pin or an unpin committed by
    another store handle (another process, here another connection) moves it."""
    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 2)
    with open_store(store_url) as reader, open_store(store_url) as writer:
        seen = [reader.change_token()]
        assert reader.change_token() == seen[-1]  # nothing changed: the same number
        for act in (lambda: writer.pin_model("nav_time", 1), lambda: writer.pin_model("nav_time", 2),
                    lambda: writer.unpin_model("nav_time"), lambda: writer.pin_model("nav_time", 2)):
            act()
            token = reader.change_token()
            assert token != seen[-1], "a pin change did not move the change token"
            seen.append(token)
        assert len(set(seen)) == len(seen)  # unpin then re-pin never shows an old token again


def test_prune_keeps_a_pinned_version(store_url: str, tmp_path: Path) -> None:
    """Regression: ``prune --models-keep 1`` removed a pinned old version (the pin slot
    returned nothing)."""
    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 4)
    with open_store(store_url) as s:
        s.pin_model("nav_time", 2)
        assert s.prune_models(1, dry_run=True) == [("nav_time", 1), ("nav_time", 3)]
        assert s.prune_models(1) == [("nav_time", 1), ("nav_time", 3)]
        assert [m.version for m in s.model_infos("nav_time")] == [4, 2]
        assert s.pinned_versions() == {"nav_time": 2}
        s.unpin_model("nav_time")
        assert s.prune_models(1) == [("nav_time", 2)]  # unpinned: an old version like any other


def test_concurrent_pins_each_move_the_change_number(store_url: str, tmp_path: Path) -> None:
    """Four handles (as four processes) pin the same problem 10 times each at once: every
    pin commits its own change number, so the committed maximum counts them all (a pin
    that reused a number would leave a change the token never shows)."""
    import threading

    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 2)
    errors: list[BaseException] = []

    def work(k: int) -> None:
        try:
            with open_store(store_url, lock_timeout=60) as s:
                for i in range(10):
                    s.pin_model("nav_time", 1 + (i + k) % 2)
        except BaseException as exc:  # noqa: BLE001 -- reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    [(name, _version, _at, change)] = _pin_rows(store_url)
    assert (name, change) == ("nav_time", 40)


@pytest.mark.postgres
def test_prune_waits_for_a_concurrent_pin_of_a_version_it_would_remove(pg_url: str, tmp_path: Path) -> None:
    """Regression (audit): on PostgreSQL a pin committing between prune's read of the pins and
    its DELETE left a pin on a removed version. Here a pin transaction is held open right after
    its check of the version (``pin_model``'s first statement, FOR SHARE) and its pin row; a
    prune started meanwhile must wait for it and then keep the pinned version."""
    import threading

    spec = write_specs(tmp_path)
    train_versions(pg_url, spec, 3)
    eng = sa.create_engine(pg_url)
    from roll_cli.store.schema import models

    pruned: list[list[tuple[str, int]]] = []
    with eng.connect() as c, c.begin():
        c.execute(sa.select(models.c.version).where(models.c.name == "nav_time", models.c.version == 1)
                  .with_for_update(read=True)).first()
        c.execute(model_pins.insert().values(name="nav_time", version=1, pinned_at=sa.func.now(), change=1))

        def prune() -> None:
            with open_store(pg_url) as s:
                pruned.append(s.prune_models(1))

        t = threading.Thread(target=prune)
        t.start()
        t.join(1.5)
        assert t.is_alive(), f"prune did not wait for the open pin: it removed {pruned}"
    t.join(30)
    eng.dispose()
    assert pruned == [[("nav_time", 2)]]  # v1 is pinned now, v3 the newest
    with open_store(pg_url) as s:
        assert [m.version for m in s.model_infos("nav_time")] == [3, 1] and s.pinned_versions() == {"nav_time": 1}
