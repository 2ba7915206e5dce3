"""``roll collect`` campaigns on the local executor: every collect is a campaign; the
stored experiences do not depend on the number of workers; ``--resume`` runs only what
is missing or cut off; ``roll store campaigns``; bad options are exit 2."""

from __future__ import annotations

import builtins
import os
import signal
import sys
from pathlib import Path

import pytest

from roll_cli.stages.campaign import wait_until
from tests.campaign.common import BASE, kill_session, roll, roll_json, roll_process, run_rows, stored_values

pytestmark = pytest.mark.timeout(300)


def test_jobs_do_not_change_the_stored_experiences(tmp_path: Path) -> None:
    one, two = str(tmp_path / "one.db"), str(tmp_path / "two.db")
    a = roll_json(*BASE, "--runs", "4", "--seed", "3", "--store", one)
    b = roll_json(*BASE, "--runs", "4", "--seed", "3", "--jobs", "2", "--store", two)
    assert a["campaign"]["done"] == b["campaign"]["done"] == 4
    assert [r["status"] for r in b["runs"]] == ["succeeded"] * 4
    assert a["experiences"] == b["experiences"] == {"navigation": 8}
    va = stored_values(one)
    assert va and va == stored_values(two)
    assert run_rows(two) == [(1, i, 3 + i, "succeeded") for i in range(4)]


def test_store_campaigns_lists_counts(tmp_path: Path) -> None:
    db = str(tmp_path / "s.db")
    roll_json(*BASE, "--runs", "2", "--store", db)
    [c] = roll_json("store", "campaigns", "--store", db)
    assert (c["id"], c["runs"], c["done"], c["failed"], c["missing"]) == (1, 2, 2, 0, 0)
    assert c["parameters"]["args"] == {"n": 2} and c["parameters"]["seed"] == 0
    code, out, _ = roll("store", "campaigns", "--store", db)
    assert code == 0 and "campaigns (1)" in out


def test_resume_runs_only_missing_and_cut_off_indices(tmp_path: Path) -> None:
    """A campaign whose driver was killed: its done runs stay, its RUNNING row and its
    never-begun indices are run by --resume, and the counts are exact."""
    db = str(tmp_path / "r.db")
    p = roll_process(*BASE, "--runs", "6", "--jobs", "2", "--store", db)
    try:
        from roll_cli.store import open_store

        def some_done() -> bool:
            if not Path(db).exists():
                return False
            try:
                with open_store(db, readonly=True) as s:
                    cs = s.campaigns()
                    return bool(cs) and cs[0].done >= 1
            except Exception:
                return False

        assert wait_until(some_done, 200), p.stderr.read() if p.poll() is not None else "no run done"
    finally:
        kill_session(p)  # the driver and its workers, mid-campaign
    before = roll_json("store", "campaigns", "--store", db)[0]
    assert before["done"] < 6 or pytest.skip("the campaign finished before the kill")
    out = roll_json("collect", "--resume", "1", "--store", db)
    assert out["campaign"]["done"] == 6 and out["campaign"]["missing"] == 0
    assert len(out["runs"]) == 6 - before["done"]  # only the missing ones ran
    assert run_rows(db) == [(1, i, i, "succeeded") for i in range(6)]  # exactly once each
    again = roll_json("collect", "--resume", "1", "--store", db)
    assert again["runs"] == [] and run_rows(db) == [(1, i, i, "succeeded") for i in range(6)]
    one = str(tmp_path / "one.db")
    roll_json(*BASE, "--runs", "6", "--store", one)
    assert stored_values(one) == stored_values(db)


def test_bad_campaign_options_are_exit_2(tmp_path: Path) -> None:
    db = tmp_path / "x.db"
    code, _, err = roll("collect", "--resume", "7", "--store", str(db))
    assert code == 2 and "no store here" in err
    have = tmp_path / "have.db"
    assert roll("store", "init", "--store", str(have))[0] == 0
    code, _, err = roll("collect", "--resume", "7", "--store", str(have))
    assert code == 2 and "no campaign 7" in err
    code, _, err = roll("collect", "--runs", "2", "--store", str(db))
    assert code == 2 and "Missing option '--spec'" in err
    code, _, err = roll(*BASE, "--executor", "spark", "--store", str(db))
    assert code == 2 and "--executor" in err
    code, _, err = roll(*BASE, "--jobs", "2", "--store", "sqlite://")
    assert code == 2 and "in-memory store cannot hold a campaign" in err
    assert not db.exists()


def test_executor_ray_without_ray_names_the_pip_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = builtins.__import__

    def no_ray(name: str, *a: object, **k: object) -> object:
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real(name, *a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_ray)
    monkeypatch.delitem(sys.modules, "ray", raising=False)
    db = tmp_path / "n.db"
    code, _, err = roll(*BASE, "--executor", "ray", "--store", str(db))
    assert code == 2 and "pip install 'roll-cli[ray]'" in err
    assert not db.exists()


def test_ctrl_c_cancels_and_prints_the_resume_command(tmp_path: Path) -> None:
    from roll_cli.store import open_store

    db = str(tmp_path / "i.db")
    p = roll_process(*BASE, "--runs", "8", "--jobs", "2", "--store", db)
    try:
        def running() -> bool:
            try:
                with open_store(db, readonly=True) as s:
                    cs = s.campaigns()
                    return bool(cs) and cs[0].running >= 1
            except Exception:
                return False

        assert wait_until(lambda: Path(db).exists() and running(), 200)
        os.kill(p.pid, signal.SIGINT)  # the driver only: it cancels its workers itself
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            kill_session(p)
    if p.returncode == 0:
        pytest.skip("the campaign finished before the interrupt")
    assert p.returncode == 130, err
    assert f"roll collect --resume 1 --store {db}" in err
    out = roll_json("collect", "--resume", "1", "--store", db)
    assert out["campaign"]["done"] == 8
    assert run_rows(db) == [(1, i, i, "succeeded") for i in range(8)]


def test_resume_takes_no_spec_or_plan(tmp_path: Path) -> None:
    db = str(tmp_path / "s.db")
    roll_json(*BASE, "--runs", "1", "--store", db)
    code, _, err = roll("collect", "--resume", "1", "--spec", BASE[2], "--store", db)
    assert code == 2 and "--resume takes the campaign's own specs and plan" in err
    assert run_rows(db) == [(1, 0, 0, "succeeded")]


class _FakeRay:
    """Just enough of ``ray`` for :func:`connect_ray`: a running cluster whose alive
    nodes have these addresses (one machine here: another host can only be faked; the
    real cluster's case is in ``test_ray_hosts.py``)."""

    def __init__(self, *addresses: str) -> None:
        self.addresses = addresses

    def is_initialized(self) -> bool:
        return True

    def nodes(self) -> list[dict[str, object]]:
        return [{"Alive": True, "NodeManagerAddress": a} for a in self.addresses] + [
            {"Alive": False, "NodeManagerAddress": "10.255.0.9"}]


def test_a_sqlite_store_refuses_ray_workers_on_another_host() -> None:
    from roll_cli.core.errors import RollError
    from roll_cli.stages.campaign import connect_ray

    assert connect_ray(_FakeRay("127.0.0.1", "127.0.0.1"), None, 2, "sqlite") is False  # two nodes, this machine
    assert connect_ray(_FakeRay("10.255.0.7"), None, 2, "postgresql") is False
    with pytest.raises(RollError, match=r"Ray workers on another host \(10\.255\.0\.7; the file"):
        connect_ray(_FakeRay("10.255.0.7"), None, 2, "sqlite")  # one node, but not here
