"""Helpers of the campaign tests: ``roll`` in-process and as a subprocess, and the
stored experiences of a store as plain values (no ids, no wall times) to compare."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from typer.testing import CliRunner

from roll_cli.cli.app import app

ROOT = Path(__file__).resolve().parents[2]
SPEC = str(ROOT / "specs" / "navigation_time.yaml")
PLAN = str(ROOT / "plans" / "random_navigation.yaml")
#: A short campaign run: 2 navigations per run.
BASE = ["collect", "--spec", SPEC, "--plan", PLAN, "--args", "{n: 2}", "--no-trace"]


def roll(*args: str) -> tuple[int, str, str]:
    """``roll ARGS`` in this process: (exit code, stdout, stderr)."""
    r = CliRunner().invoke(app, list(args), env={"COLUMNS": "200"})
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


def roll_json(*args: str) -> Any:
    """``roll ARGS --json``'s output; the command must succeed."""
    code, out, err = roll(*args, "--json")
    assert code == 0, (out, err)
    try:
        return json.loads(out)
    except ValueError:
        raise AssertionError(f"not JSON: {out!r} {err!r}") from None


def roll_process(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    """``roll ARGS`` as a subprocess in its own session (kill it with its group)."""
    return subprocess.Popen([sys.executable, "-m", "roll_cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**(os.environ if env is None else env), "COLUMNS": "200"})


def engine(url: str) -> sa.Engine:
    """A plain engine on a store (sqlite path or URL)."""
    return sa.create_engine(url if "://" in url else f"sqlite:///{url}")


def stored_values(url: str) -> list[tuple[Any, ...]]:
    """Every stored experience value by (seed, automaton, occurrence, datum), sorted."""
    eng = engine(url)
    try:
        with eng.connect() as c:
            rows = c.execute(sa.text(
                "SELECT r.seed, e.automaton, e.occurrence, e.t_begin, e.t_end, e.outcome, d.name, d.event, d.seq, "
                "d.t, d.kind, d.num, d.text FROM runs r JOIN experiences e ON e.run_id = r.id "
                "JOIN data_values d ON d.experience_id = e.id")).all()
    finally:
        eng.dispose()
    return sorted(tuple(r) for r in rows)


def run_rows(url: str) -> list[tuple[Any, ...]]:
    """(campaign id, index, seed, status) of every run row, sorted."""
    eng = engine(url)
    try:
        with eng.connect() as c:
            rows = c.execute(sa.text("SELECT campaign_id, campaign_index, seed, status FROM runs")).all()
    finally:
        eng.dispose()
    return sorted(tuple(r) for r in rows)


def _session(sid: int) -> list[int]:
    """Pids of the processes of session ``sid``: the driver started with
    ``start_new_session`` and everything it started (Ray's workers have process groups of
    their own, but stay in its session)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[-1].split()
            if len(fields) > 3 and int(fields[3]) == sid:
                out.append(int(d))
    return out


def kill_session(p: subprocess.Popen[str]) -> None:
    """SIGKILL a :func:`roll_process` and every process of its session; wait until they are gone."""
    from roll_cli.stages.campaign import wait_until

    for pid in [p.pid, *_session(p.pid)]:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    p.communicate(timeout=60)
    assert wait_until(lambda: not _session(p.pid), 60), _session(p.pid)


def import_ray() -> Any:
    """``ray``, or a skip (a failure under ``ROLL_REQUIRE_RAY=1``, as CI sets it)."""
    import pytest

    try:
        import ray
    except ImportError:
        if os.environ.get("ROLL_REQUIRE_RAY") == "1":
            pytest.fail("ROLL_REQUIRE_RAY=1 but ray is not installed (pip install -e '.[dev]')")
        pytest.skip("ray is not installed (pip install 'roll-cli[ray]'); set ROLL_REQUIRE_RAY=1 to fail instead")
    return ray


@contextlib.contextmanager
def local_ray(num_cpus: int, prefix: str) -> Iterator[Any]:
    """A local Ray cluster of ``num_cpus`` logical CPUs in a temp folder of its own (a short
    one under /tmp: Ray's socket paths); shut down and the folder removed after."""
    import shutil
    import tempfile

    ray = import_ray()
    if ray.is_initialized():
        ray.shutdown()
    tmp = tempfile.mkdtemp(prefix=prefix, dir="/tmp")
    try:
        ray.init(num_cpus=num_cpus, include_dashboard=False, _temp_dir=tmp, logging_level="ERROR", log_to_driver=False)
        yield ray
    finally:
        ray.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)

