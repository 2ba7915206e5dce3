"""Helpers of the executor tests of ``roll evaluate --runs`` and ``roll experiment
figure7``: a trained store in the pybullet kitchen (the shipped navigation-time specs, a
short plan of three random navigations), the evaluation command, and a store's rows as
plain values to compare (every table an evaluation writes, wall-clock times left out)."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path
from typing import Any

from tests.campaign.common import ROOT, roll_json

SPECS = ROOT / "specs"
#: Three random navigations a run (the shipped ``random-navigation`` plan, imported).
PLAN = f"""\
imports: [{ROOT / "plans" / "random_navigation.yaml"}]
plans:
  short-nav:
    body:
      - random-navigation: {{n: 3}}
"""
#: The tables an evaluation (and the collect before it) writes.
TABLES = ("runs", "tasks", "experiences", "data_values", "evaluations")
#: The columns that hold wall-clock times (they differ between any two executions).
WALL_CLOCK = frozenset({"wall_start", "wall_end", "created_at", "collected_at"})

def trained_store(root: Path) -> tuple[Path, Path]:
    """(the plan file, a store with 4 collected runs and a navigation_time model) under ``root``."""
    plan = root / "plan.yaml"
    plan.write_text(PLAN)
    db = root / "base.db"
    roll_json("collect", "--spec", str(SPECS / "navigation_time.yaml"), "--plan", str(plan), "--runs", "4",
              "--no-trace", "--store", str(db))
    roll_json("abstract", "--spec", str(SPECS / "abstract" / "navigation.yaml"), "--store", str(db))
    roll_json("learn", "--spec", str(SPECS / "learn" / "navigation_time.yaml"), "--store", str(db))
    return plan, db


def copy_store(db: Path, to: Path) -> Path:
    """A copy of a closed SQLite store."""
    shutil.copyfile(db, to)
    return to


def evaluate_args(plan: Path, db: Path, runs: int, *extra: str) -> list[str]:
    """``roll evaluate`` of the navigation_time model against the programmed function."""
    return ["evaluate", "--model", str(SPECS / "learn" / "navigation_time.yaml"), "--plan", str(plan),
            "--baseline", "programmed_navigation_time", "--runs", str(runs), "--store", str(db), *extra]


def rows(db: Path) -> dict[str, list[tuple[Any, ...]]]:
    """Every row of the tables an evaluation writes, by table, sorted: every column (ids
    included) but the wall-clock times."""
    out: dict[str, list[tuple[Any, ...]]] = {}
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        for t in TABLES:
            cols = [r[1] for r in c.execute(f"PRAGMA table_info({t})") if r[1] not in WALL_CLOCK]
            out[t] = sorted(c.execute(f"SELECT {', '.join(cols)} FROM {t}").fetchall(), key=repr)  # noqa: S608
    return out
