"""Shared CLI helpers: error handling (exit 2), JSON output, the store option."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable, Sequence
from typing import Annotated, Any, TypeVar

import typer
from typer.core import TyperArgument, TyperCommand, TyperGroup, TyperOption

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
    """Turn :class:`RollError` into a clear one-line message on stderr and exit code 2;
    under ``--json`` (a ``json_out`` parameter that is true) the error is also printed
    on stdout as ``{"error": {"message", "file", "line"}}``."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        as_json = kwargs.get("json_out") is True
        try:
            return fn(*args, **kwargs)
        except RollError as exc:
            if as_json:
                print_json(error_json(exc.message, exc.file, exc.line))
            _error(str(exc))
        except BrokenPipeError:  # `roll ... | head`: the reader left; stop quietly, as `cat` does
            _quiet_broken_pipe()
        except OSError as exc:  # an --out that cannot be written, a full disk, ...
            where = f"{exc.filename}: " if exc.filename else ""
            if as_json:
                print_json(error_json(str(exc.strerror or exc), None if exc.filename is None else str(exc.filename),
                                      None))
            _error(f"{where}{exc.strerror or exc}")

    return wrapper  # type: ignore[return-value]


def error_json(message: str, file: str | None, line: int | None) -> dict[str, Any]:
    """The ``--json`` form of an error (printed on stdout besides the line on stderr)."""
    return {"error": {"message": message, "file": file, "line": line}}


def _click() -> Any:
    """The click that typer runs on (typer >= 0.29 vendors its own as ``typer._click``)."""
    import typer.core

    vendored = getattr(typer.core, "_click", None)
    if vendored is not None:
        return vendored
    import click

    return click


def _wants_json(args: Sequence[str]) -> bool:
    """``--json`` among a command's arguments (before a ``--``)."""
    for a in args:
        if a == "--":
            return False
        if a == "--json":
            return True
    return False


class RollGroup(TyperGroup):
    """typer's group with click's conventions, for the whole command tree below it.

    Help: a flag shows no value type (typer's rich help draws ``--json <bool>``), and a
    repeatable option or a variadic argument shows the type of one value (``<path>``,
    not ``<list[Path]>``). Errors: a usage error (unknown option, a value outside the
    choices, a missing option) is one line on stderr, ``error: WHAT (roll CMD --help)``,
    and exit 2, as every other bad input; run with ``--json`` it is also printed on
    stdout as ``{"error": {"message", "file", "line"}}``.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        conventional_params(self)

    def get_help_option(self, ctx: Any) -> Any:
        """``--help``, drawn as a flag."""
        return _conventional_help(super().get_help_option(ctx))

    def make_context(self, info_name: str | None, args: list[str], parent: Any = None, **extra: Any) -> Any:
        """Parse the group's own options; a usage error under ``--json`` is also JSON."""
        wanted = _wants_json(args)
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except _click().exceptions.UsageError as exc:
            _usage_error(exc, wanted)
            raise

    def invoke(self, ctx: Any) -> Any:
        """Run the subcommand; a usage error of it under ``--json`` is also JSON."""
        protected = getattr(ctx, "_protected_args", None)
        wanted = _wants_json([*(protected if protected is not None else ctx.protected_args), *ctx.args])
        try:
            return super().invoke(ctx)
        except _click().exceptions.UsageError as exc:
            _usage_error(exc, wanted)
            raise


def _usage_error(exc: Any, wanted: bool) -> None:
    """A click usage error as one line on stderr (and as JSON on stdout under
    ``--json``), then exit 2. "No arguments: show the help" is left to click."""
    if type(exc).__name__ == "NoArgsIsHelpError":
        return
    message = exc.format_message().replace("Value error, ", "")
    if wanted:
        print_json(error_json(message, None, None))
    ctx = getattr(exc, "ctx", None)
    hint = f" (see {ctx.command_path} --help)" if ctx is not None and ctx.command_path else ""
    _error(message.rstrip() + hint)


def conventional_params(command: Any) -> None:
    """Give every parameter of ``command`` and of its subcommands click's help display
    (see :class:`RollGroup`). Only typer's own parameter classes are changed."""
    if not hasattr(TyperOption, "display_type_rich"):
        return  # an older typer draws click's metavars itself
    if type(command) is TyperCommand:
        command.__class__ = _ConventionalCommand
    elif type(command) is TyperGroup:
        command.__class__ = RollGroup
    for p in getattr(command, "params", ()):
        if type(p) is TyperOption:
            p.__class__ = _ConventionalOption
        elif type(p) is TyperArgument:
            p.__class__ = _ConventionalArgument
    for sub in getattr(command, "commands", {}).values():
        conventional_params(sub)


def _conventional_help(option: Any) -> Any:
    if type(option) is TyperOption:
        option.__class__ = _ConventionalOption
    return option


class _ConventionalCommand(TyperCommand):
    """A typer command whose ``--help`` is drawn as a flag."""

    def get_help_option(self, ctx: Any) -> Any:
        """``--help``, drawn as a flag."""
        return _conventional_help(super().get_help_option(ctx))


def _one_value_type(param: Any, ctx: Any) -> str | None:
    """``<path>`` for a ``list[Path]`` parameter (one value of it), else ``None``."""
    from pathlib import PurePath
    from typing import get_args

    desc = getattr(param, "type_descriptor", None)
    if desc is None or not desc.is_list or param.metavar is not None:
        return None
    args = get_args(desc.annotation)
    if len(args) != 1:
        return None
    (elem,) = args
    if desc.is_choice and desc.choices is not None:
        label = "|".join(str(getattr(c, "value", c)) for c in desc.choices)
    elif isinstance(elem, type) and issubclass(elem, PurePath):
        label = desc.path_type
    else:
        label = getattr(elem, "__name__", str(elem))
    return f"<{label}>"


class _ConventionalOption(TyperOption):
    """A typer option drawn as click draws it: no type on flags, one value's type on
    repeatable options."""

    def display_type_rich(self, ctx: Any) -> str | None:
        """The value type shown in help."""
        if self.is_flag:
            return None
        return _one_value_type(self, ctx) or super().display_type_rich(ctx)


class _ConventionalArgument(TyperArgument):
    """A typer argument whose variadic form shows one value's type (``files... <path>``)."""

    def display_type_rich(self, ctx: Any) -> str | None:
        """The value type shown in help."""
        return _one_value_type(self, ctx) or super().display_type_rich(ctx)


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
