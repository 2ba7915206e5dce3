"""``roll report``: open the store read-only and write the HTML report
(:func:`roll_cli.report.build.write_report`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from roll_cli.core.errors import SpecError

if TYPE_CHECKING:
    from roll_cli.report.build import ReportResult


def write_store_report(store_url: str, out: str | Path, *, figure7: str | Path | None = None, force: bool = False,
                       run_limit: int | None = None, lock_timeout: float | None = None) -> ReportResult:
    """Write the report of the store ``store_url`` into the directory ``out``.

    The store is opened for reading only (it is never written, and its files are
    protected outputs). ``figure7`` is a ``roll experiment figure7 --out`` directory.

    Raises:
        RollError: ``figure7`` is not an experiment's directory; ``run_limit`` is not positive.
        OutputError: ``out`` may not be written (see :mod:`roll_cli.report.build`).
        StoreError: The store cannot be opened or read.
    """
    from roll_cli.report.build import preflight, write_report
    from roll_cli.stages.session import output_policy
    from roll_cli.store import open_store

    fig_dir: Path | None = None
    if figure7 is not None:
        from roll_cli.report.figure7_html import check_figure7_dir

        fig_dir = check_figure7_dir(figure7)  # one line, exit 2: not a directory, no figure7.csv
    if run_limit is not None and run_limit < 1:
        raise SpecError(f"--runs must be at least 1, not {run_limit}")
    policy = output_policy(force, store_url)
    target = Path(out).expanduser()
    preflight(target.absolute(), policy)  # refuse before the store is even opened
    store = open_store(store_url, readonly=True, lock_timeout=lock_timeout)
    try:
        return write_report(store, target, policy=policy, figure7_dir=fig_dir, run_limit=run_limit)
    finally:
        store.close()
