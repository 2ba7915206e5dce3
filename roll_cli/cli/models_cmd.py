"""``roll models``: the model registry (list, show, pin, unpin), in MLflow's spirit."""

from __future__ import annotations

import typer

from roll_cli.cli.common import RollGroup

models_app = typer.Typer(
    help="The model registry: each learning problem's versions, their metrics and lineage; pin a version.",
    no_args_is_help=True,
    cls=RollGroup,
)
