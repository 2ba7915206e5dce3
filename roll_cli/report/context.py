"""What every page of a report is written through: :class:`ReportContext`.

A page never opens a file itself. It renders a template (:meth:`ReportContext.render`),
embeds a chart (:meth:`ReportContext.chart`) and writes other files (:meth:`ReportContext.asset`);
the context writes them into the report's staging directory (see :mod:`roll_cli.report.build`),
and the builder moves them into place only when every page has been written. So a page that
fails, or a refusal found at the end, leaves the report directory as it was.

jinja2 and markupsafe are imported here, and this module is imported only by ``roll report``
(lazily, from the stage), so ``roll --help`` stays fast.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any

from roll_cli.core.outputs import OutputError, OutputPolicy

if TYPE_CHECKING:
    import jinja2
    import markupsafe

    from roll_cli.store import ExperienceStore

#: Where the templates are (package data).
TEMPLATES = Path(__file__).parent / "templates"
#: The report's own static files (package data), copied into ``assets/``.
STATIC = Path(__file__).parent / "assets"

#: A chart's element id: it lands in HTML and in a script, so only these characters.
_DIV_ID = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,127}")
#: What must not appear raw in JSON inside a ``<script>`` (``</script>``, ``<!--``, entities).
_SCRIPT_UNSAFE = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}
_SCRIPT_UNSAFE_RE = re.compile("[<>&\u2028\u2029]")


def _plain(value: Any) -> Any:
    """JSON-able data for plotly: non-finite numbers become ``null`` (a gap), arrays and
    numpy scalars plain lists and numbers."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return _plain(tolist())
    if isinstance(value, datetime):
        return value.isoformat()
    return str(value)


def _default(value: Any) -> Any:
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return tolist()
    if isinstance(value, datetime):
        return value.isoformat()
    return str(value)


def script_json(value: Any) -> str:
    """``value`` as JSON that is safe inside an HTML ``<script>`` element (strangers'
    names cannot close the element or start a comment)."""
    try:  # the usual case: plain data, encoded by json's C encoder in one go
        text = json.dumps(value, allow_nan=False, separators=(",", ":"), default=_default)
    except ValueError:  # a non-finite number somewhere: becomes null
        text = json.dumps(_plain(value), allow_nan=False, separators=(",", ":"))
    return _SCRIPT_UNSAFE_RE.sub(lambda m: _SCRIPT_UNSAFE[m.group(0)], text)


def check_rel(rel: str) -> PurePosixPath:
    """A page's file name relative to the report root: a plain relative POSIX path that
    stays inside the report (no ``..``, no absolute path, no empty part).

    Raises:
        OutputError: It would leave the report directory.
    """
    p = PurePosixPath(rel)
    if not rel or p.is_absolute() or "\\" in rel or any(part in ("", ".", "..") for part in rel.split("/")):
        raise OutputError(f"report file name {rel!r} must be a relative path inside the report")
    return p


def root_of(rel: str) -> str:
    """The relative prefix from the page ``rel`` back to the report root (``""``, ``"../"``)."""
    return "../" * (len(check_rel(rel).parts) - 1)


@dataclass
class ReportContext:
    """The report being written, as the pages see it.

    Attributes:
        store: The store, opened read-only.
        out: The report directory (absolute). Files a page writes through :meth:`render`
            and :meth:`asset` appear there when the whole report is committed.
        policy: The output policy (``force``; the store's files are protected).
        figure7_dir: ``roll report --figure7 DIR`` (an experiment's ``--out``), else ``None``.
        nav: ``(href relative to the report root, title)`` of the available pages.
        staging: Where files are written until the report is committed (inside ``out``).
        written: The files written so far, relative to the root (POSIX), in order.
        cache: Data pages share (the bulk reads of :mod:`roll_cli.report.data`), by key.
    """

    store: ExperienceStore
    out: Path
    policy: OutputPolicy
    figure7_dir: Path | None
    nav: list[tuple[str, str]]
    staging: Path
    written: list[str] = field(default_factory=list)
    cache: dict[str, Any] = field(default_factory=dict)
    generated_at: str = field(default_factory=lambda: datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC"))
    _env: jinja2.Environment | None = None
    _seen: set[str] = field(default_factory=set)

    # ------------------------------------------------------------------ templates
    def env(self) -> jinja2.Environment:
        """The jinja2 environment: the report's templates, autoescape on for every
        template (specs, task names and plan results are strangers' data), strict
        undefined names."""
        if self._env is None:
            import jinja2

            env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)),
                                     autoescape=True, undefined=jinja2.StrictUndefined,
                                     trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)
            env.filters["num"] = format_number
            env.filters["secs"] = format_seconds
            env.filters["automaton_id"] = slug
            env.filters["slug"] = slug
            env.filters["basename"] = lambda p: PurePosixPath(str(p)).name
            env.globals["script_json"] = lambda v: _markup(script_json(v))
            self._env = env
        return self._env

    def render(self, template: str, rel: str, **values: object) -> Path:
        """Render ``templates/<template>`` to ``out/rel``; returns ``out/rel``.

        The template sees ``nav``, ``root`` (the prefix from ``rel`` back to the report
        root: ``""`` or ``"../"``), ``current`` (``rel``), ``generated_at`` and ``values``.
        """
        root = root_of(rel)
        text = self.env().get_template(template).render(
            nav=self.nav, root=root, current=rel, generated_at=self.generated_at, **values)
        return self.asset(rel, text)

    # ------------------------------------------------------------------ charts
    def chart(self, figure: Mapping[str, object], div_id: str, *, height: int = 360) -> markupsafe.Markup:
        """A plotly figure (a plain dict ``{"data": [...], "layout": {...}}``) as a
        ``<div class="roll-chart">`` and the script that draws it with the report's one
        ``assets/plotly.min.js`` (loaded by ``base.html.j2``).

        Raises:
            ValueError: ``div_id`` is not a plain id (letters, digits, ``-``, ``_``).
        """
        if not _DIV_ID.fullmatch(div_id):
            raise ValueError(f"chart id {div_id!r} must be letters, digits, '-' or '_', starting with a letter")
        h = max(120, min(int(height), 4000))
        layout = dict(figure.get("layout") or {})  # type: ignore[call-overload]
        layout.setdefault("height", h)
        layout.setdefault("margin", {"l": 60, "r": 20, "t": 40, "b": 50})
        config = {"displaylogo": False, "responsive": True, "modeBarButtonsToRemove": ["sendDataToCloud"]}
        data = figure.get("data") or []
        return _markup(
            f'<div class="roll-chart" id="{div_id}" style="height:{h}px"></div>\n'
            f'<script>Plotly.newPlot("{div_id}",{script_json(data)},{script_json(layout)},'
            f"{script_json(config)});</script>")

    # ------------------------------------------------------------------ files
    def asset(self, rel: str, data: bytes | str) -> Path:
        """Write ``data`` to ``out/rel`` (staged until the report is committed); returns
        ``out/rel``. A report writes each file once.

        Raises:
            OutputError: ``rel`` leaves the report, or was written already in this report.
        """
        p = check_rel(rel)
        key = p.as_posix()
        if key in self._seen:
            raise OutputError(f"report file {key} was written twice")
        target = self.staging / p
        target.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, str):
            data = data.encode("utf-8")
        with open(target, "xb") as fh:
            fh.write(data)
        self._seen.add(key)
        self.written.append(key)
        return self.out / p

    def copy_asset(self, rel: str, source: Path) -> Path:
        """Copy the file ``source`` to ``out/rel`` (staged; a hard link where possible)."""
        import shutil

        p = check_rel(rel)
        key = p.as_posix()
        if key in self._seen:
            raise OutputError(f"report file {key} was written twice")
        target = self.staging / p
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)
        self._seen.add(key)
        self.written.append(key)
        return self.out / p

    def has(self, rel: str) -> bool:
        """Whether this report has written ``rel`` already."""
        return check_rel(rel).as_posix() in self._seen

    def rel(self, path: Path) -> str:
        """A path this context returned, relative to the report root (POSIX)."""
        return Path(os.path.relpath(path, self.out)).as_posix()


def _markup(text: str) -> markupsafe.Markup:
    import markupsafe

    return markupsafe.Markup(text)


def slug(text: str, prefix: str = "a") -> str:
    """A stable HTML id for a name (an automaton's path, a model's name): its letters and
    digits, and a short hash so that two names never share an id."""
    import hashlib

    base = re.sub(r"[^A-Za-z0-9_-]+", "-", str(text)).strip("-")[:60]
    return f"{prefix}-{base}-{hashlib.sha1(str(text).encode('utf-8')).hexdigest()[:6]}"


def format_number(value: object, digits: int = 3) -> str:
    """A number for a table cell: integers as they are, floats to ``digits`` significant
    digits, ``None`` as a dash."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.{digits}g}" if abs(value) < 10 ** digits else f"{value:,.0f}"
    return str(value)


def format_seconds(value: object) -> str:
    """Simulated seconds for a cell (``12.3 s``), a dash for ``None``."""
    if value is None:
        return "—"
    if isinstance(value, int | float) and math.isfinite(value):
        return f"{value:.3g} s" if abs(value) < 100 else f"{value:,.0f} s"
    return str(value)
