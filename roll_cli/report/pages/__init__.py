"""The report's pages. Each module exposes ``PAGE``, an object with the :class:`Page`
protocol; :data:`PAGE_MODULES` is their order in the navigation.

Owners while the report is being built: overview, runs, automata (framework owner);
models, behaviour, figure7 (second owner). Add a page by adding a module here.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from roll_cli.report.context import ReportContext

#: Page modules under ``roll_cli.report.pages``, in navigation order.
PAGE_MODULES = ("overview", "runs", "automata", "models", "behaviour", "figure7")


class Page(Protocol):
    """One page (or a family of pages, such as one per run) of the report.

    Attributes:
        name: The file stem of its main page (``index`` for the overview), also its nav key.
        title: Its navigation title.
    """

    name: str
    title: str

    def available(self, ctx: ReportContext) -> bool:
        """Whether this report has the page (figure7 only with --figure7, say)."""
        ...

    def write(self, ctx: ReportContext) -> list[Path]:
        """Write the page(s) through ``ctx``; return the files written."""
        ...
