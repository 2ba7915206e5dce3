"""Shared pieces of the hardening tests: toy-world plans and specs, CLI runners that check
the error contract, and store row counts."""

from __future__ import annotations

import os
import re
import sqlite3
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from typer.testing import CliRunner

from roll_cli.cli.app import app

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
TABLES = ("runs", "tasks", "specs", "experiences", "data_values", "abstract_rows", "abstract_state", "models",
          "evaluations")

PLAN = """\
plans:
  tour:
    params: {n: 3}
    body:
      - let: {i: 0}
      - loop:
          while: "i < n"
          body:
            - navigate: {goal: "'counter'"}
            - navigate: {goal: "'start'"}
            - set: {i: "i + 1"}
      - return: i
"""

SPEC = """\
automata:
  - automaton: navigation
    invariant: {plan-execution: navigate}
    begin:
      start: pose(fluent("robot"))
      goal: place_pose(local("goal")) if is_place(local("goal")) else pose(local("goal"))
      carrying: fluent("carrying")
    end:
      outcome: status()
"""

ABSTRACTION = """\
abstraction:
  name: nav
  source: {experience: navigation, collect: ../nav.yaml}
  inputs: {start: start@begin, goal: goal@begin, carrying: carrying@begin}
  steps:
    - filter: "outcome == 'succeeded'"
    - features:
        duration: "t_end - t_begin"
        distance: "distance(start, goal)"
        carrying: "1 if carrying else 0"
"""

LEARNING = """\
learning-problem:
  name: nav_time
  function: nav_time(start, goal, carrying)
  experience: nav
  features: [distance, carrying]
  target: duration
  learner: {class: sklearn.tree.DecisionTreeRegressor, params: {min_samples_leaf: 2}}
  fallback: programmed_navigation_time(start, goal)
  min-rows: 5
  cv-folds: 3
"""


@dataclass(frozen=True)
class Project:
    """A small project in a temporary directory: a toy plan, an experience spec, an
    abstraction and a learning problem laid out like the shipped ones."""

    root: Path
    plan: Path
    spec: Path
    abstraction: Path
    learning: Path
    db: Path


def make_project(root: Path) -> Project:
    """Write the toy project files under ``root``."""
    (root / "specs" / "abstract").mkdir(parents=True, exist_ok=True)
    (root / "specs" / "learn").mkdir(parents=True, exist_ok=True)
    plan = root / "plan.yaml"
    plan.write_text(PLAN)
    spec = root / "specs" / "nav.yaml"
    spec.write_text(SPEC)
    ab = root / "specs" / "abstract" / "nav.yaml"
    ab.write_text(ABSTRACTION)
    le = root / "specs" / "learn" / "nav.yaml"
    le.write_text(LEARNING)
    return Project(root, plan, spec, ab, le, root / "roll.db")


def counts(db: Path) -> dict[str, int]:
    """Row counts of every table of a SQLite store (empty if there is no store yet)."""
    if not db.exists() or db.stat().st_size == 0:
        return {}
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        have = {r[0] for r in c.execute("select name from sqlite_master where type='table'")}
        return {t: c.execute(f"select count(*) from {t}").fetchone()[0] for t in TABLES if t in have}  # noqa: S608


_runner = CliRunner()
_TRACE = re.compile(r"Traceback \(most recent call last\)|^\s+File \".*\", line \d+", re.M)


@dataclass(frozen=True)
class Outcome:
    """What a command did."""

    exit_code: int
    output: str


def invoke(args: Sequence[str]) -> Outcome:
    """Run ``roll ARGS`` in-process and check the contract: it ended by ``SystemExit``
    (never another exception), with exit 0, 1 or 2 and no traceback in the output."""
    res = _runner.invoke(app, list(args), catch_exceptions=True)
    out = res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), (
        f"roll {' '.join(args)} raised {type(res.exception).__name__}: {res.exception}\n{out}")
    assert not _TRACE.search(out), f"traceback in the output of roll {' '.join(args)}:\n{out}"
    assert res.exit_code in (0, 1, 2), (res.exit_code, out)
    return Outcome(res.exit_code, out)


def assert_user_error(outcome: Outcome, file: str | Path | None = None) -> str:
    """Exit 2 with a one-line ``error:`` message (naming ``file``); returns the message."""
    assert outcome.exit_code == 2, outcome.output
    lines = [ln for ln in outcome.output.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, outcome.output
    msg = lines[0]
    if file is not None:
        assert str(file) in msg, (file, msg)
    return msg


def roll_proc(args: Sequence[str], *, cwd: Path = ROOT, timeout: float = 120,
              env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``python -m roll_cli.cli.app ARGS`` in a real process (bounded in time)."""
    full_env = {**os.environ, **(env or {})}
    return subprocess.run([PY, "-m", "roll_cli.cli.app", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=full_env, check=False)


def roll_popen(args: Sequence[str], *, cwd: Path = ROOT) -> subprocess.Popen[str]:
    """Start ``roll ARGS`` in the background."""
    return subprocess.Popen([PY, "-m", "roll_cli.cli.app", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def assert_clean_proc(res: subprocess.CompletedProcess[str]) -> None:
    """A process ended with exit 0/1/2 and no traceback."""
    assert "Traceback" not in res.stderr + res.stdout, res.stderr
    assert res.returncode in (0, 1, 2), (res.returncode, res.stderr)


def rewrite_schema(blob: bytes, change: Callable[[dict[str, Any]], None]) -> bytes:
    """A skops archive with its ``schema.json`` changed in place by ``change`` (the other
    members copied as they are): how the model-blob tests forge a dump."""
    import io
    import json
    import zipfile

    zin = zipfile.ZipFile(io.BytesIO(blob))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "schema.json":
                schema = json.loads(data)
                change(schema)
                data = json.dumps(schema).encode()
            zout.writestr(name, data)
    return out.getvalue()
