"""``roll store ...`` in-process: a small Typer app that mounts ``store_app`` (CliRunner)."""

from __future__ import annotations

import typer
from typer.testing import CliRunner

from roll_cli.cli.store_cmd import store_app

_app = typer.Typer()
_app.add_typer(store_app, name="store")
_runner = CliRunner()


def roll_store(*args: str) -> tuple[int, str, str]:
    """Run ``roll store ARGS``; (exit code, stdout, stderr). It must end by ``SystemExit``
    or normally, never by another exception."""
    r = _runner.invoke(_app, ["store", *args], env={"COLUMNS": "200"})
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    return r.exit_code, r.stdout, r.stderr
