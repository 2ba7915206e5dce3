"""The ``roll`` command. Imports stay light here: stages (and with them pybullet,
scikit-learn and SQLAlchemy) are imported inside the commands, so ``roll --help`` is fast."""

from __future__ import annotations

import typer

from roll_cli.cli.common import user_errors
from roll_cli.core.errors import NotBuiltError

app = typer.Typer(
    name="roll",
    help="RoLL, the Robot Learning Language: collect experience with automata while the robot "
    "works, abstract it, learn from it, and evaluate what was learned.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _not_built(what: str, issue: str) -> None:
    raise NotBuiltError(f"'{what}' is not built yet ({issue}).")


@app.command()
@user_errors
def evaluate() -> None:
    """Compare learned models and programmed functions against what a plan run did."""
    _not_built("roll evaluate", "see the Figure 7 issue")


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
