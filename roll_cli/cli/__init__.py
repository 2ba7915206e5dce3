"""The typer app: one thin command per stage, rich rendering, ``--json``."""
