"""Shared CLI helpers: error handling (exit 2), JSON output, the store option."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import typer

from roll_cli.core.errors import USER_ERROR_EXIT, RollError

F = TypeVar("F", bound=Callable[..., Any])

DEFAULT_STORE = "data/roll.db"

#: The options every command with a store or a result shares.
StoreOpt = Annotated[str | None, typer.Option("--store", help="SQLAlchemy URL or SQLite path "
                                              "(env ROLL_STORE; default data/roll.db)")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the result as JSON.")]
LockTimeoutOpt = Annotated[float | None, typer.Option(
    "--lock-timeout", metavar="SECONDS",
    help="How long to wait while another process holds the SQLite store's lock "
         "(env ROLL_LOCK_TIMEOUT; default 30).")]
LOCK_TIMEOUT_ENV = "ROLL_LOCK_TIMEOUT"
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace existing output files (never the store or an input).")]


def store_url(store: str | None) -> str:
    """The store to use: ``--store``, else ``$ROLL_STORE``, else ``data/roll.db``."""
    return store or os.environ.get("ROLL_STORE") or DEFAULT_STORE


def lock_timeout(value: float | None) -> float | None:
    """The lock timeout to use: ``--lock-timeout``, else ``$ROLL_LOCK_TIMEOUT``, else
    ``None`` (the store's default, 30 s).

    Raises:
        RollError: Not a finite number of seconds >= 0.
    """
    import math

    where = "--lock-timeout"
    if value is None:
        env = os.environ.get(LOCK_TIMEOUT_ENV, "").strip()
        if not env:
            return None
        where = LOCK_TIMEOUT_ENV
        try:
            value = float(env)
        except ValueError:
            raise RollError(f"{where} must be a number of seconds, not {env[:40]!r}") from None
    if not math.isfinite(value) or value < 0:
        raise RollError(f"{where} must be a finite number of seconds >= 0, not {value}")
    return float(value)


def user_errors(fn: F) -> F:
    """Turn :class:`RollError` into a clear one-line message on stderr and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except RollError as exc:
            _error(str(exc))
        except BrokenPipeError:  # `roll ... | head`: the reader left; stop quietly, as `cat` does
            _quiet_broken_pipe()
        except OSError as exc:  # an --out that cannot be written, a full disk, ...
            where = f"{exc.filename}: " if exc.filename else ""
            _error(f"{where}{exc.strerror or exc}")

    return wrapper  # type: ignore[return-value]


def _quiet_broken_pipe() -> None:
    """Exit with 141 (128 + SIGPIPE), as a shell tool killed by SIGPIPE would, without a
    message; stdout goes to /dev/null so that the interpreter's final flush stays quiet."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    raise SystemExit(141)


def _error(message: str) -> None:
    """Print one plain-text error line on stderr and exit with code 2 (the message may
    hold file names and expressions with [ ] or :x:, so it is never read as markup)."""
    from rich.console import Console
    from rich.text import Text

    Console(stderr=True, highlight=False, soft_wrap=True, emoji=False).print(
        Text.assemble(("error:", "bold red"), " ", message))
    raise typer.Exit(USER_ERROR_EXIT)


def print_json(data: Any) -> None:
    """Print a result as strict JSON on stdout (non-finite numbers as "inf"/"-inf"/"nan")."""
    from roll_cli.core.values import strict_json

    sys.stdout.write(strict_json(data, indent=2) + "\n")
