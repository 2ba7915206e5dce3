"""Campaigns in the store (schema 0007), on SQLite and PostgreSQL: one row per
(campaign, index), a complete index is never begun again, a RUNNING row left by a dead
attempt is replaced and never counted as done, and a watermark never skips a run that
commits late."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
import sqlalchemy as sa

from roll_cli.core.enums import RunStatus
from roll_cli.core.errors import StoreError
from roll_cli.store import open_store
from roll_cli.store.schema import runs
from tests.store import factory


def _campaign(s, n: int = 4) -> int:  # type: ignore[no-untyped-def]
    return s.create_campaign(10, n, {"plan_file": "/p.yaml", "specs": ["/s.yaml"], "args": {"n": 2}})


def test_a_complete_index_is_not_begun_again(store_url: str) -> None:
    with open_store(store_url) as s:
        cid = _campaign(s)
        sid = s.register_spec("experience", "k", "h1", factory.SPEC_TEXT)
        rid = s.begin_campaign_run(cid, 0, factory.info(seed=10), datetime.now(UTC))
        assert rid is not None
        s.finish_run(rid, factory.summary(), factory.tree("h1"), {"h1": sid})
        # a retried task's second attempt: nothing is begun, nothing written
        assert s.begin_campaign_run(cid, 0, factory.info(seed=10), datetime.now(UTC)) is None
        assert s.run_count() == 1
        c = s.campaign(cid)
        assert (c.runs, c.done, c.failed, c.running, c.missing) == (4, 1, 1, 0, 3)
        assert s.campaign_missing(cid) == [range(1, 4)]


def test_the_unique_key_refuses_a_second_row_of_an_index(store_url: str) -> None:
    with open_store(store_url) as s:
        cid = _campaign(s)
        s.begin_campaign_run(cid, 1, factory.info(), datetime.now(UTC))
        row = {"plan": "p", "world": "kitchen", "seed": 1, "roll_version": "x", "wall_start": datetime.now(UTC),
               "status": "succeeded", "campaign_id": cid, "campaign_index": 1}
        with pytest.raises(sa.exc.IntegrityError), s.engine.begin() as c:
            c.execute(runs.insert().values(**row))
        # runs outside campaigns (NULL, NULL) are not constrained
        s.begin_run(factory.info())
        s.begin_run(factory.info())
        assert s.run_count() == 3


def test_a_running_row_is_replaced_and_the_old_attempt_writes_nothing(store_url: str) -> None:
    with open_store(store_url) as s:
        cid = _campaign(s, 2)
        sid = s.register_spec("experience", "k", "h1", factory.SPEC_TEXT)
        dead = s.begin_campaign_run(cid, 0, factory.info(seed=10), datetime.now(UTC))
        assert dead is not None
        c = s.campaign(cid)
        assert (c.done, c.running, c.missing) == (0, 1, 2)  # RUNNING is never done
        assert s.campaign_missing(cid) == [range(0, 2)]
        new = s.begin_campaign_run(cid, 0, factory.info(seed=10), datetime.now(UTC))
        assert new is not None and new != dead and not s.run_exists(dead)
        with pytest.raises(StoreError):  # the superseded attempt finishing late
            s.finish_run(dead, factory.summary(), factory.tree("h1"), {"h1": sid})
        s.finish_run(new, factory.summary(RunStatus.SUCCEEDED), factory.tree("h1"), {"h1": sid})
        assert [r.id for r in s.runs()] == [new]
        c = s.campaign(cid)
        assert (c.done, c.failed, c.running, c.missing) == (1, 0, 0, 1)
        assert [x.id for x in s.campaigns()] == [cid]


def test_a_watermark_never_skips_a_run_that_commits_late(store_url: str) -> None:
    """Run 0 begins first and commits last (run ids no longer follow commit order): an
    incremental reader that read up to run 1's experiences still gets run 0's."""
    with open_store(store_url) as s:
        cid = _campaign(s, 2)
        sid = s.register_spec("experience", "k", "h1", factory.SPEC_TEXT)
        early = s.begin_campaign_run(cid, 0, factory.info(seed=10), datetime.now(UTC))
        late = s.begin_campaign_run(cid, 1, factory.info(seed=11), datetime.now(UTC))
        assert early is not None and late is not None and early < late
        s.finish_run(late, factory.summary(), factory.tree("h1", tag="late"), {"h1": sid})
        seen = s.experiences("place", spec_hash="h1")
        mark = max(e.id for e in seen)
        s.finish_run(early, factory.summary(), factory.tree("h1", tag="early"), {"h1": sid})
        after = s.experiences("place", spec_hash="h1", after_id=mark)
        assert {e.run_id for e in after} == {early} and len(after) == len(seen)
