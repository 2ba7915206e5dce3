"""A ``roll experiment figure7 --out`` directory, read back for people: the claims with
their pass and fail marks and measured ratios, claim 3's second reading, the robustness
over seeds, the figure and the exact command.

:func:`read_figure7` reads the files the experiment wrote (``figure7.csv``,
``second-reading.csv``, ``report.md``, ``figure7.png``) and recomputes the claims from
the CSV with the experiment's own pure functions (:mod:`roll_cli.evaluation.figure7`,
:mod:`roll_cli.evaluation.robustness`): the numbers a page shows are the ratios the
claims test, and a claim whose recomputed mark or figures differ from ``report.md``'s
is shown with a warning rather than silently one way or the other.

Two writers share one template body (``figure7_content.html.j2``): the report's Figure 7
page (:mod:`roll_cli.report.pages.figure7`) and :func:`write_figure7_html`, the
self-contained ``report.html`` beside ``report.md`` (one file: the stylesheet inline,
the figure the PNG beside it, no script, no network).
"""

from __future__ import annotations

import math
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from roll_cli.core.errors import RollError

if TYPE_CHECKING:
    from roll_cli.core.outputs import OutputPolicy
    from roll_cli.evaluation.figure7 import Row
    from roll_cli.evaluation.robustness import ClaimRobustness

#: The files of an experiment's ``--out`` directory this reads.
CSV = "figure7.csv"
SECOND_CSV = "second-reading.csv"
REPORT_MD = "report.md"
PNG = "figure7.png"
#: What :func:`write_figure7_html` writes beside them.
REPORT_HTML = "report.html"
#: The largest file of the directory this reads (a figure7.csv of 1000 seeds x 30
#: iterations is ~4 MB); a larger one is refused, not read.
MAX_FILE_BYTES = 64 * 1024 * 1024

_COMMAND = re.compile(r"^`(roll experiment figure7\b[^`]*)`(?::\s*(.*))?$")
_CLAIMS_HEADER = "| # | claim | measured | result |"


class Figure7DirError(RollError):
    """A ``--figure7`` directory that is not a ``roll experiment figure7 --out`` directory
    (exit 2, nothing written)."""


@dataclass(frozen=True)
class ClaimView:
    """One claim as the pages show it.

    Attributes:
        label: ``1`` .. ``6``, or ``3b`` (claim 3's second reading).
        text: The claim.
        measured: The measured figures, as ``report.md`` states them (else recomputed).
        passed: PASS (True) or FAIL.
        ratio: The one figure the claim tests (recomputed from the CSV); NaN when the
            claim rests on no rows.
        ratio_name: What the ratio is (``natural / programmed``).
        test: The test it must pass (``≤ 1.1``).
        differs: Why ``report.md`` and the recomputation disagree; empty when they agree.
    """

    label: str
    text: str
    measured: str
    passed: bool
    ratio: float
    ratio_name: str
    test: str
    differs: str = ""

    @property
    def ratio_value(self) -> float | None:
        """The ratio for a ``data-value`` (``None`` for NaN)."""
        return None if math.isnan(self.ratio) else self.ratio


@dataclass
class Figure7View:
    """What a Figure 7 page shows, read from an experiment's ``--out`` directory.

    Attributes:
        dir: The directory (resolved).
        command: The ``roll experiment figure7`` command line that made it (``report.md``
            records it), ``None`` if ``report.md`` does not.
        wall: The wall time note after the command (``9 s wall on this machine.``).
        exit_note: ``report.md``'s exit code sentence.
        seeds, iterations, switch_at: The protocol's parameters (from the command; else
            from the CSV: its last iteration, and the last iteration of its first plan).
        rows, second_rows: ``figure7.csv`` and ``second-reading.csv``.
        claims: The protocol's claims (``report.md``'s table, checked against the CSV).
        second: Claim 3's second reading (``None`` without ``second-reading.csv``).
        robustness: Per claim over the seeds (and ``3b``).
        png: ``figure7.png`` when it exists.
        warnings: What is missing or disagrees, in words.
    """

    dir: Path
    command: str | None
    wall: str
    exit_note: str
    seeds: list[int]
    iterations: int
    switch_at: int
    rows: list[Row]
    second_rows: list[Row]
    claims: list[ClaimView]
    second: ClaimView | None
    robustness: list[ClaimRobustness]
    png: Path | None
    warnings: list[str] = field(default_factory=list)

    @property
    def passed(self) -> int:
        """How many protocol claims passed."""
        return sum(c.passed for c in self.claims)

    def series(self) -> dict[str, list[tuple[int, float, float, float]]]:
        """Per predictor: ``(iteration, mean, min, max)`` of the error over the seeds, by
        iteration (the figure's points and band)."""
        from roll_cli.evaluation.figure7 import PREDICTORS

        out: dict[str, list[tuple[int, float, float, float]]] = {}
        for p in PREDICTORS:
            by_it: dict[int, list[float]] = {}
            for r in self.rows:
                if r.predictor == p:
                    by_it.setdefault(r.iteration, []).append(r.mae_s)
            if by_it:
                out[p] = [(i, math.fsum(v) / len(v), min(v), max(v)) for i, v in sorted(by_it.items())]
        return out


    def per_iteration(self) -> tuple[list[str], list[tuple[int, str, dict[str, float | None]]]]:
        """The predictors, and per iteration its plan(s) and each predictor's mean error
        over the seeds (``None`` where it has no row)."""
        series = self.series()
        means = {p: {i: m for i, m, _lo, _hi in pts} for p, pts in series.items()}
        plans: dict[int, dict[str, None]] = {}
        for r in sorted(self.rows, key=lambda r: (r.iteration, r.seed)):
            plans.setdefault(r.iteration, {})[r.plan] = None
        return list(series), [(i, ", ".join(ps), {p: means[p].get(i) for p in series}) for i, ps in plans.items()]


def _read(path: Path) -> str:
    """A regular file's text, bounded.

    Raises:
        Figure7DirError: not a regular file, too large, or not UTF-8.
    """
    from roll_cli.spec.files import read_text

    try:
        return read_text(path, limit=MAX_FILE_BYTES, what="figure7 file")
    except UnicodeDecodeError:
        raise Figure7DirError("not a text file", file=str(path)) from None
    except RollError as exc:
        raise Figure7DirError(exc.message, file=exc.file or str(path), line=exc.line) from None


def _rows(path: Path) -> list[Row]:
    """A figure7 CSV's rows.

    Raises:
        Figure7DirError: a header or value that is not figure7.csv's.
    """
    import csv
    import io

    from roll_cli.evaluation.figure7 import CSV_COLUMNS, Row

    text = _read(path)
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None or tuple(header) != CSV_COLUMNS:
        raise Figure7DirError(f"not a figure7 CSV: its header is not {','.join(CSV_COLUMNS)}", file=str(path),
                              line=1)
    rows: list[Row] = []
    for n, rec in enumerate(reader, start=2):
        if not rec:
            continue
        try:
            seed, it, plan, pred, n_train, mae = rec
            row = Row(int(seed), int(it), plan, pred, int(n_train), float(mae))
        except ValueError:
            raise Figure7DirError("not a figure7 row (seed,iteration,plan,predictor,n_train,mae_s)",
                                  file=str(path), line=n) from None
        if not math.isfinite(row.mae_s) or row.iteration < 1:
            raise Figure7DirError(f"not a figure7 row: iteration {row.iteration}, error {row.mae_s}",
                                  file=str(path), line=n)
        rows.append(row)
    return rows


@dataclass(frozen=True)
class _Markdown:
    command: str | None
    wall: str
    exit_note: str
    claims: list[tuple[str, str, str, str]]  # number, claim, measured, PASS/FAIL


def parse_report_md(text: str) -> _Markdown:
    """The command, the exit note and the claims table of a ``report.md`` (as
    :func:`roll_cli.evaluation.figure7.report` writes it). Linear in the text."""
    command, wall, exit_note = None, "", ""
    claims: list[tuple[str, str, str, str]] = []
    in_table = False
    for line in text.splitlines():
        s = line.strip()
        if command is None and (m := _COMMAND.match(s)):
            command, wall = m.group(1), (m.group(2) or "").strip()
            continue
        if not exit_note and s.startswith("Exit code:"):
            exit_note = s
            continue
        if s == _CLAIMS_HEADER and not claims:
            in_table = True
            continue
        if in_table:
            if not s.startswith("|"):
                in_table = False
                continue
            if s.startswith("|---"):
                continue
            cells = [c.strip() for c in s.strip("|").split("|")]
            if len(cells) >= 4:
                # a claim's text never holds "|"; the measured figures neither
                claims.append((cells[0], " | ".join(cells[1:-2]), cells[-2], cells[-1]))
    return _Markdown(command, wall, exit_note, claims)


def _parameters(command: str | None, rows: list[Row]) -> tuple[int, int, list[str]]:
    """Iterations and switch-at: the command's options when it names them, else from
    the rows (the last iteration; the last iteration of the first plan). Also the
    warnings when the command and the rows disagree."""
    iterations = max((r.iteration for r in rows), default=0)
    first_plan = min(rows, key=lambda r: r.iteration).plan if rows else None
    switch_at = max((r.iteration for r in rows if r.plan == first_plan), default=iterations)
    warnings: list[str] = []
    if not command:
        return iterations, switch_at, warnings
    try:
        words = shlex.split(command)
    except ValueError:
        words = []
    opts = {w: words[i + 1] for i, w in enumerate(words[:-1]) if w.startswith("--")}
    try:
        cmd_it = int(opts.get("--iterations", iterations))
        cmd_sw = int(opts.get("--switch-at", switch_at))
    except ValueError:
        return iterations, switch_at, [f"{REPORT_MD}: the command's --iterations or --switch-at is not a number"]
    if rows and cmd_it != iterations:
        warnings.append(f"{CSV} has iterations 1..{iterations}, the command says --iterations {cmd_it}")
    return cmd_it, cmd_sw, warnings


def check_figure7_dir(directory: str | Path) -> Path:
    """Check that ``directory`` is an experiment's ``--out`` directory (it holds
    ``figure7.csv``); returns it resolved.

    Raises:
        Figure7DirError: it is not a directory, or has no ``figure7.csv``.
    """
    d = Path(directory).expanduser()
    if not d.is_dir():
        raise Figure7DirError("--figure7: not a directory (give a `roll experiment figure7 --out` directory)",
                              file=str(directory))
    if not (d / CSV).is_file():
        raise Figure7DirError(f"--figure7: no {CSV} in this directory (give a `roll experiment figure7 --out` "
                              "directory)", file=str(directory))
    return d.resolve()


def read_figure7(directory: str | Path) -> Figure7View:
    """Read an experiment's ``--out`` directory (see the module doc).

    Raises:
        Figure7DirError: not such a directory, or a file in it that is not what the
            experiment writes.
    """
    from roll_cli.evaluation.figure7 import CLAIM_TESTS, check_claims, second_reading
    from roll_cli.evaluation.robustness import robustness

    d = check_figure7_dir(directory)
    rows = _rows(d / CSV)
    if not rows:
        raise Figure7DirError(f"{CSV} has no rows", file=str(d / CSV))
    second_rows = _rows(d / SECOND_CSV) if (d / SECOND_CSV).is_file() else []
    md = parse_report_md(_read(d / REPORT_MD)) if (d / REPORT_MD).is_file() else None
    warnings: list[str] = []
    if md is None:
        warnings.append(f"no {REPORT_MD} in {d}: the claims below are recomputed from {CSV} alone, and the "
                        "command that made them is unknown")
    command = md.command if md else None
    iterations, switch_at, more = _parameters(command, rows)
    warnings += more
    computed = check_claims(rows, switch_at=switch_at, iterations=iterations)
    written = {num: (text, measured, result) for num, text, measured, result in (md.claims if md else [])}
    claims: list[ClaimView] = []
    for c in computed:
        name, test = CLAIM_TESTS.get(c.number, ("", ""))
        got = written.get(c.label)
        if got is None:
            if md is not None:
                warnings.append(f"{REPORT_MD} has no claim {c.label}; it is recomputed from {CSV}")
            claims.append(ClaimView(c.label, c.text, c.measured, c.passed, c.ratio, name, test))
            continue
        text, measured, result = got
        differs = []
        if result not in ("PASS", "FAIL") or (result == "PASS") != c.passed:
            differs.append(f"{REPORT_MD} says {result}, {CSV} gives {'PASS' if c.passed else 'FAIL'}")
        if measured != c.measured or text != c.text:
            differs.append(f"{CSV} gives: {c.text}: {c.measured}")
        claims.append(ClaimView(c.label, text, measured, result == "PASS", c.ratio, name, test, "; ".join(differs)))
    extra = sorted(set(written) - {c.label for c in computed})
    if extra:
        warnings.append(f"{REPORT_MD} has claims {', '.join(extra)} that {CSV} does not give "
                        f"(with --iterations {iterations} --switch-at {switch_at})")
    sr = second_reading(rows, second_rows, switch_at=switch_at) if second_rows else None
    robust = robustness(rows, second_rows, switch_at=switch_at, iterations=iterations)
    second = None
    if sr is not None:
        r3b = next((r for r in robust if r.label == sr.label), None)
        second = ClaimView(sr.label, sr.text, sr.measured, sr.passed, sr.ratio,
                           r3b.ratio_name if r3b else "", r3b.test if r3b else "")
    return Figure7View(dir=d, command=command, wall=md.wall if md else "", exit_note=md.exit_note if md else "",
                       seeds=sorted({r.seed for r in rows}), iterations=iterations, switch_at=switch_at, rows=rows,
                       second_rows=second_rows, claims=claims, second=second, robustness=robust,
                       png=d / PNG if (d / PNG).is_file() else None, warnings=warnings)


def figure7_values(view: Figure7View, *, png_src: str | None) -> dict[str, object]:
    """The values ``figure7_content.html.j2`` renders (``png_src``: the figure's
    relative ``src``, ``None`` without one)."""
    from roll_cli.evaluation.robustness import CONFIDENCE

    return {"f7": view, "png_src": png_src, "confidence": f"{CONFIDENCE:.0%}",
            "f7_chart": None}


def _css() -> str:
    """The report's stylesheet, inlined into the standalone page."""
    from roll_cli.report.context import STATIC

    try:
        return (STATIC / "report.css").read_text(encoding="utf-8")
    except OSError:
        return ""


def render_figure7_html(view: Figure7View) -> str:
    """The standalone page's HTML (``report.html``): one file, the stylesheet inline,
    the figure the ``figure7.png`` beside it; no script and no network."""
    import jinja2
    import markupsafe

    from roll_cli.report.context import TEMPLATES, format_number

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                             keep_trailing_newline=True)
    env.filters["num"] = format_number
    css = _css().replace("</", "<\\/")  # a stylesheet cannot close its <style> element
    values = figure7_values(view, png_src=PNG if view.png is not None else None)
    return env.get_template("figure7_standalone.html.j2").render(css=markupsafe.Markup(css), **values)


#: The marker in the head of every ``report.html`` roll writes (``figure7_standalone.html.j2``):
#: under ``--force`` only a file that carries it is replaced.
GENERATOR_MARK = '<meta name="generator" content="roll experiment figure7">'
#: How much of an existing ``report.html`` is read to find the marker (it is in the head).
_MARK_BYTES = 4096


def is_roll_figure7_html(path: Path) -> bool:
    """Whether ``path`` is a ``report.html`` roll wrote: a regular file whose first
    :data:`_MARK_BYTES` bytes carry :data:`GENERATOR_MARK` (only they are read)."""
    try:
        if path.is_symlink() or not path.is_file():
            return False
        with open(path, "rb") as fh:
            head = fh.read(_MARK_BYTES)
    except OSError:
        return False
    return GENERATOR_MARK in head.decode("utf-8", errors="replace")


def check_figure7_html(target: Path, policy: OutputPolicy) -> Path:
    """Check that ``target`` (an experiment's ``report.html``) may be written: it is new,
    or ``policy.force`` is given and roll wrote it (it carries :data:`GENERATOR_MARK`, as
    the MCAP export checks its header). Returns the checked path.

    Raises:
        OutputError: it exists without ``force``; it exists and roll did not write it
            (``--force`` or not); it may not be written (the store, a directory, ...).
    """
    import os

    from roll_cli.core.outputs import OutputError, check_output

    path = check_output(Path(target), policy, what="result file")
    if os.path.lexists(path) and not is_roll_figure7_html(path):
        raise OutputError(f"refusing to overwrite {path}: it is not a report.html roll wrote "
                          "(--force replaces only those; move it away or choose another --out)")
    return path


def write_figure7_html(figure7_dir: Path, policy: OutputPolicy) -> Path:
    """Write ``figure7_dir/report.html`` beside ``report.md``: the same content as the
    report's Figure 7 page, self-contained (see :func:`render_figure7_html`). Written
    atomically under ``policy`` (an existing ``report.html`` only with ``force``, and only
    one roll wrote).

    Returns:
        The file written.

    Raises:
        Figure7DirError: the directory is not an experiment's output.
        OutputError: ``report.html`` exists (without ``force``; with it, when roll did not
            write it: :func:`check_figure7_html`) or must not be written.
    """
    from roll_cli.core.outputs import write_text

    target = check_figure7_html(Path(figure7_dir) / REPORT_HTML, policy)
    html = render_figure7_html(read_figure7(figure7_dir))
    return write_text(target, html, policy, what="result file", checked=True)
