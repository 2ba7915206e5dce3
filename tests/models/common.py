"""Helpers of the model registry tests: a store with model versions trained by the real
``roll learn`` stage on stored navigations (toy experiences, real sklearn and skops)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.stages.learn import learn
from roll_cli.store import open_store
from tests.abstraction.factories import NAV_ABSTRACTION, NAV_LEARNING, random_navs, write_run, write_yaml

#: The learning spec's function calls the toy world's programmed navigation time.
LEARNING = NAV_LEARNING.replace("programmed(start, goal)", "programmed_navigation_time(start, goal)")


def write_specs(root: Path) -> Path:
    """The abstraction and the learning spec under ``root``; the learning spec's path."""
    write_yaml(root / "abstract" / "nav.yaml", NAV_ABSTRACTION)
    return write_yaml(root / "learn" / "nav_time.yaml", LEARNING)


def train_versions(url: str, spec: Path, n: int, *, seed: int = 11) -> list[int]:
    """Store ``n`` versions of ``nav_time``, each after one more run of navigations."""
    out = []
    for i in range(n):
        with open_store(url, create=True) as st:
            write_run(st, random_navs(30 + 10 * i, seed=seed + i), seed=i)
        out.append(learn(spec, url).version)
    return out


def roll(*args: str, columns: int = 200) -> tuple[int, str, str]:
    """``roll ARGS`` in this process: (exit code, stdout, stderr)."""
    r = CliRunner().invoke(app, list(args), env={"COLUMNS": str(columns)})
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


def roll_json(*args: str) -> Any:
    """``roll ARGS --json``'s output; the command must succeed."""
    code, out, err = roll(*args, "--json")
    assert code == 0, (out, err)
    return json.loads(out)
