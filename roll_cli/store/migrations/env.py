"""Alembic environment of the experience store.

The program runs migrations through :mod:`roll_cli.store.migrate`, which hands over an
open connection (already inside a locked write transaction) in
``config.attributes["connection"]``. From the alembic command line, pass the store with
``-x url=...``.
"""

from __future__ import annotations

from alembic import context

from roll_cli.store.schema import metadata

connection = context.config.attributes.get("connection")

if connection is not None:
    context.configure(connection=connection, target_metadata=metadata, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()
else:  # the alembic command line
    from roll_cli.store.engine import make_engine, parse_target

    url = context.get_x_argument(as_dictionary=True).get("url")
    if not url:
        raise SystemExit("pass the store: alembic -c .../alembic.ini -x url=sqlite:///path upgrade head")
    engine = make_engine(parse_target(url))
    with engine.connect() as conn:
        conn = conn.execution_options(roll_write=True)
        context.configure(connection=conn, target_metadata=metadata, render_as_batch=True)
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()
