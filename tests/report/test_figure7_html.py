"""``write_figure7_html``: the self-contained ``report.html`` beside an experiment's ``report.md``, opened in a real
headless Chromium with the network blocked. The directory is written by the experiment's own writers
(``write_csv``, ``plot``, ``report``, ``robustness_markdown``) from three seeds of thirty iterations, so the claims,
the second reading and the robustness over seeds are all there; the real protocol's directory is covered by
``test_report_models.py``."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from roll_cli.core.outputs import OutputError, OutputPolicy
from roll_cli.evaluation.figure7 import ARTIFICIAL, NATURAL, PROGRAMMED, Row
from roll_cli.report.figure7_html import Figure7DirError, read_figure7, write_figure7_html
from tests.report.conftest import OpenedPage

COMMAND = "roll experiment figure7 --seeds 1-3 --iterations 30 --switch-at 15 --artificial 30 --jobs 2"


def _rows() -> tuple[list[Row], list[Row]]:
    rows, second = [], []
    for seed, art in ((1, 1.1), (2, 2.0), (3, 1.6)):
        nat = [3.0] * 10 + [1.0] * 5 + [0.5] + [2.0] * 9 + [0.8] * 5
        for i in range(1, 31):
            plan = "set-the-table" if i <= 15 else "cook-pasta"
            rows += [Row(seed, i, plan, PROGRAMMED, 0, 1.0 + 0.01 * seed), Row(seed, i, plan, NATURAL, 7 * i,
                                                                                 nat[i - 1] + 0.001 * i),
                     Row(seed, i, plan, ARTIFICIAL, 30 * i, art)]
        second += [Row(seed, 16, "cook-pasta", p, 105, v) for p, v in ((PROGRAMMED, 1.0), (NATURAL, 2.5 * seed),
                                                                         (ARTIFICIAL, art))]
    return rows, second


def write_dir(d: Path) -> Path:
    """An experiment's ``--out`` as ``roll experiment figure7`` writes it (its writers, these rows)."""
    from roll_cli.evaluation.figure7 import check_claims, plot, report, write_csv
    from roll_cli.evaluation.robustness import robustness, robustness_markdown

    rows, second = _rows()
    d.mkdir(parents=True, exist_ok=True)
    write_csv(rows, d / "figure7.csv")
    write_csv(second, d / "second-reading.csv")
    plot(rows, d / "figure7.png", switch_at=15)
    robust = robustness(rows, second)
    claims = check_claims(rows)
    failed = ", ".join(str(c.number) for c in claims if not c.passed)
    report(rows, claims, d / "report.md", header=f"`{COMMAND}`: 12 s wall on this machine.",
           exit_note=f"Exit code: 0 (claim(s) {failed} failed; the claims are reported, not enforced).",
           notes=lambda: "## Robustness over 3 seeds\n\n" + robustness_markdown(robust))
    return d


def _report_md_claims(text: str) -> list[list[str]]:
    lines = text.splitlines()
    i = lines.index("| # | claim | measured | result |")
    out = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        out.append([c.strip() for c in line.strip("|").split("|")])
    return out


def test_standalone_page_is_self_contained_and_equals_report_md(tmp_path: Path, page: OpenedPage) -> None:
    from roll_cli.evaluation.robustness import robustness

    d = write_dir(tmp_path / "f7")
    html = write_figure7_html(d, OutputPolicy())
    assert html == d / "report.html"
    page.block_network()
    page.open(html)
    page.assert_clean()
    p = page.page
    assert p.eval_on_selector_all("script, link[rel=stylesheet], iframe, object", "els => els.length") == 0
    assert p.eval_on_selector_all("img", "els => els.map(e => [e.getAttribute('src'), e.naturalWidth])") == [
        ["figure7.png", 960]]  # the experiment's PNG beside it (8 x 4.5 in at 120 dpi)
    got = p.eval_on_selector_all("table[data-roll=figure7-claims] tr[data-claim]", """rs => rs.map(r => [
        r.children[0].innerText, r.children[1].innerText, r.children[2].innerText,
        r.querySelector('[data-result]').dataset.result])""")
    assert got == _report_md_claims((d / "report.md").read_text())
    assert [g[3] for g in got].count("FAIL") >= 1  # the claims table shows failures too (claim 3 on these rows)
    assert p.locator("[data-roll=figure7-command]").inner_text().strip() == COMMAND
    rows, second = _rows()
    want = robustness(rows, second)
    shown = p.eval_on_selector_all("table[data-roll=figure7-robustness] tr[data-claim]", """rs => rs.map(r => [
        r.dataset.claim, Number(r.children[3].dataset.value), Number(r.children[4].dataset.value)])""")
    assert [(s[0], s[1]) for s in shown] == [(r.label, r.holds) for r in want]
    assert [s[2] for s in shown] == pytest.approx([r.pooled_ratio for r in want], rel=1e-9)
    assert p.locator("table[data-roll=figure7-second-reading] tr[data-claim='3b']").count() == 1
    assert p.locator("[data-roll=figure7-differs]").count() == 0
    assert p.locator("[data-roll=figure7-passed]").get_attribute("data-value") == str(
        sum(1 for g in got if g[3] == "PASS"))
    page.screenshot("figure7-standalone")


def test_an_existing_report_html_is_kept_without_force(tmp_path: Path) -> None:
    d = write_dir(tmp_path / "f7")
    (d / "report.html").write_text("mine")
    with pytest.raises(OutputError, match="exists"):
        write_figure7_html(d, OutputPolicy())
    assert (d / "report.html").read_text() == "mine"
    assert sorted(p.name for p in d.iterdir()) == ["figure7.csv", "figure7.png", "report.html", "report.md",
                                                   "second-reading.csv"]  # no temporary file left
    # --force replaces only a report.html roll wrote (F3): this one is the user's
    with pytest.raises(OutputError, match="not a report.html roll wrote"):
        write_figure7_html(d, OutputPolicy(force=True))
    assert (d / "report.html").read_text() == "mine"
    (d / "report.html").unlink()
    write_figure7_html(d, OutputPolicy())
    first = (d / "report.html").read_text()
    assert first.startswith("<!DOCTYPE html>")
    (d / "report.md").write_text((d / "report.md").read_text() + "\n")  # changed results ...
    write_figure7_html(d, OutputPolicy(force=True))  # ... and roll's own report.html is replaced
    assert (d / "report.html").read_text().startswith("<!DOCTYPE html>")
    assert sorted(p.name for p in d.iterdir()) == ["figure7.csv", "figure7.png", "report.html", "report.md",
                                                   "second-reading.csv"]


def test_experiment_force_refuses_a_report_html_roll_did_not_write_before_it_runs(tmp_path: Path) -> None:
    """F3: ``roll experiment figure7 --force`` with someone's report.html in --out is one line, exit 2,
    before any seed runs (no seed store appears); roll's own report.html passes the check."""
    import os
    import subprocess
    import sys

    from roll_cli.stages.experiment import check_figure7_outputs

    d = tmp_path / "out"
    d.mkdir()
    (d / "report.html").write_text("<!DOCTYPE html><title>my notes</title>\n")
    cmd = [sys.executable, "-m", "roll_cli", "experiment", "figure7", "--out", str(d), "--force",
           "--seeds", "1", "--iterations", "2", "--switch-at", "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=tmp_path,
                          env={**os.environ, "COLUMNS": "300", "PYTHONPATH": str(Path(__file__).resolve().parents[2])})
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: refusing to overwrite") and "roll wrote" in lines[0]
    assert sorted(p.name for p in d.iterdir()) == ["report.html"]  # nothing ran, nothing written
    assert (d / "report.html").read_text() == "<!DOCTYPE html><title>my notes</title>\n"
    with pytest.raises(OutputError, match="not a report.html roll wrote"):
        check_figure7_outputs([1], d, force=True)
    mine = write_dir(tmp_path / "f7")
    write_figure7_html(mine, OutputPolicy())
    check_figure7_outputs([1], mine, force=True)  # roll's own: --force may replace it
    with pytest.raises(OutputError, match="exists"):
        check_figure7_outputs([1], mine, force=False)


def test_a_directory_that_is_not_an_experiments_is_refused(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(Figure7DirError, match="no figure7.csv"):
        write_figure7_html(empty, OutputPolicy())
    assert list(empty.iterdir()) == []
    with pytest.raises(Figure7DirError, match="not a directory"):
        read_figure7(tmp_path / "missing")
    bad = write_dir(tmp_path / "bad")
    (bad / "figure7.csv").write_text("seed,iteration,plan,predictor,n_train,mae_s\n1,1,x,natural,3,oops\n")
    with pytest.raises(Figure7DirError) as err:
        write_figure7_html(bad, OutputPolicy())
    assert err.value.line == 2 and str(err.value).startswith(str(bad / "figure7.csv"))
    assert not (bad / "report.html").exists()


def test_a_report_md_that_disagrees_with_the_csv_is_shown(tmp_path: Path, page: OpenedPage) -> None:
    d = write_dir(tmp_path / "f7")
    md = (d / "report.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| 1 |"))
    assert line.endswith("| PASS |")
    (d / "report.md").write_text(md.replace(line, line[: -len("PASS |")] + "FAIL |"))
    view = read_figure7(d)
    assert [c.label for c in view.claims if c.differs] == ["1"]
    html = write_figure7_html(d, OutputPolicy())
    page.block_network()
    page.open(html)
    page.assert_clean()
    warn = page.page.locator("tr[data-claim='1'] [data-roll=figure7-differs]")
    assert warn.is_visible() and "report.md says FAIL" in warn.inner_text()
    assert page.page.locator("[data-roll=figure7-differs]").count() == 1


def test_without_report_md_the_claims_are_recomputed_and_said_so(tmp_path: Path) -> None:
    from roll_cli.evaluation.figure7 import check_claims

    d = write_dir(tmp_path / "f7")
    (d / "report.md").unlink()
    view = read_figure7(d)
    assert view.command is None and any("no report.md" in w for w in view.warnings)
    rows, _ = _rows()
    want = check_claims(rows, switch_at=15, iterations=30)  # switch and length read off the CSV's plans
    assert [(c.label, c.passed, c.measured) for c in view.claims] == [(c.label, c.passed, c.measured) for c in want]
    assert all(math.isclose(a.ratio, b.ratio) for a, b in zip(view.claims, want, strict=True))
