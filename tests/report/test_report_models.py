"""The report's Models, Behaviour and Figure 7 pages, opened in a real headless Chromium with the network blocked,
on a store made by real runs: the cheapest ``roll experiment figure7`` (one seed, two iterations, the small
kitchen: collect, abstract, learn and evaluate through the stages, two versions of two models), then
``specs/place.yaml`` collected on cook-pasta (a behaviour model with modes), grip practice (agenda findings), an
evaluation that repeats a training run (``--allow-training-runs``) and a pinned version.

The numbers on the pages are checked against the store and the commands that compute them (``roll model``,
``roll agenda``, ``report.md``), not against the page's own code."""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from roll_cli.core.outputs import OutputPolicy, sqlite_files
from tests.report.conftest import OpenedPage

ROOT = Path(__file__).resolve().parents[2]
SMALL = str(ROOT / "data" / "worlds" / "kitchen_small.yaml")
GRIP_PLAN = ROOT / "tests" / "behaviour" / "plans" / "grip_contexts.yaml"


@dataclass(frozen=True)
class Built:
    """The store, the figure7 directory, the report and what was done to make them."""

    store: str
    figure7: Path
    report: Path
    flagged_evaluations: tuple[int, ...]  # evaluation ids stored with --allow-training-runs on a training run
    pinned: tuple[str, int]


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Built]:
    from roll_cli.report.build import write_report
    from roll_cli.stages.evaluate import evaluate
    from roll_cli.stages.experiment import MODELS, NATURAL, PLANS, figure7, seed_store
    from roll_cli.stages.run import collect
    from roll_cli.store import open_store

    base = tmp_path_factory.mktemp("report-models")
    out = base / "f7"
    cwd = os.getcwd()
    os.chdir(base)  # the shipped plans and specs are found from anywhere
    try:
        figure7([1], iterations=2, switch_at=1, artificial=5, jobs=1, world=SMALL, out=out)
    finally:
        os.chdir(cwd)
    db = base / "store.db"
    shutil.copyfile(seed_store(out, 1), db)  # the figure7 directory stays as the experiment left it
    url = str(db)
    collect([ROOT / "specs" / "place.yaml"], ROOT / "plans" / "cook_pasta.yaml", url, runs=2, seed=0,
            world_file=SMALL)
    collect([], GRIP_PLAN, url, runs=2, seed=0, args={"rounds": 4}, world_file=SMALL)
    # seed 10001 is the natural collect run of iteration 1: a repeat of a training run of v1 and v2
    ev = evaluate([str(MODELS[NATURAL])], PLANS["set-the-table"], url, seed=10_001, world_file=SMALL,
                  baselines=["programmed_navigation_time"], allow_training_runs=True)
    assert ev.held_out.repeats, "the fixture's evaluation must repeat a training run"
    with open_store(url) as st:
        st.pin_model("navigation_time_natural", 1)
    report = base / "report"
    with open_store(url, readonly=True) as st:
        write_report(st, report, policy=OutputPolicy(False, sqlite_files(url)), figure7_dir=out)
    yield Built(url, out, report, tuple(ev.evaluation_ids), ("navigation_time_natural", 1))


def _rendered_charts(page: OpenedPage) -> tuple[int, int]:
    """(charts, charts with plotly's SVG drawn)."""
    p = page.page
    n = p.locator(".roll-chart").count()
    drawn = p.eval_on_selector_all(".roll-chart", "els => els.filter(e => e.querySelector('svg.main-svg')).length")
    return n, int(drawn)


def _images(page: OpenedPage) -> list[int]:
    return page.page.eval_on_selector_all("img.roll-img", "els => els.map(e => e.complete ? e.naturalWidth : 0)")


def _open(page: OpenedPage, path: Path) -> None:
    page.block_network()
    page.open(path)
    page.assert_clean()


# ------------------------------------------------------------------------ models

def test_models_page_versions_equal_the_store(built: Built, page: OpenedPage) -> None:
    from roll_cli.store import open_store

    _open(page, built.report / "models.html")
    n, drawn = _rendered_charts(page)
    assert n >= 2 and drawn == n
    p = page.page
    with open_store(built.store, readonly=True) as st:
        rows = st.models()
    names = sorted({r.name for r in rows})
    assert p.eval_on_selector_all("table[data-roll=model-versions]", "ts => ts.map(t => t.dataset.name)") == names
    for r in rows:
        row = p.locator(f"table[data-roll=model-versions][data-name='{r.name}'] tr[data-version='{r.version}']")
        assert row.count() == 1
        mae = row.locator("td[data-metric=mae]").get_attribute("data-value")
        rmse = row.locator("td[data-metric=rmse]").get_attribute("data-value")
        assert mae is not None and float(mae) == r.metrics["mae"]
        assert rmse is not None and float(rmse) == r.metrics["rmse"]
        n_train = row.locator("td").nth(2).get_attribute("data-value")
        assert n_train is not None and int(n_train) == r.metrics["n_train"]
        pinned = row.locator("[data-roll=pinned]").count()
        assert pinned == (1 if (r.name, r.version) == built.pinned else 0)
    page.screenshot("models")


def test_training_runs_warning_where_it_must_be_and_nowhere_else(built: Built, page: OpenedPage) -> None:
    from roll_cli.store import open_store

    _open(page, built.report / "models.html")
    p = page.page
    with open_store(built.store, readonly=True) as st:
        evals = st.evaluations()
    clean = sorted(e.id for e in evals if e.id not in built.flagged_evaluations)
    assert clean and all(e.meta.get("held_out") for e in evals if e.id in clean)
    warned = p.eval_on_selector_all("[data-roll=training-runs-warning]", "els => els.map(e => e.dataset.eval)")
    assert warned and {int(k) for k in warned} <= set(built.flagged_evaluations)
    warning = p.locator(f"[data-roll=training-runs-warning][data-eval='{min(built.flagged_evaluations)}']")
    warning.scroll_into_view_if_needed()
    assert warning.is_visible()
    assert "repeats its training run" in warning.inner_text()
    for k in clean:  # the figure7 evaluations are held out: no warning, marked held out
        assert p.locator(f"[data-roll=training-runs-warning][data-eval='{k}']").count() == 0
    marks = p.eval_on_selector_all("table[data-roll=problem-evaluations] tr[data-eval]",
                                   "rs => rs.map(r => [r.dataset.eval, !!r.querySelector('[data-roll=training-runs-mark]')])")
    assert marks
    assert all(flag == (int(k) in built.flagged_evaluations) for k, flag in marks)
    assert p.locator("[data-roll=models-flagged]").get_attribute("data-value") == "1"
    assert p.locator("[data-roll=training-runs-unknown]").count() == 0


def test_evaluation_maes_equal_roll_evaluates(built: Built, page: OpenedPage) -> None:
    """The figure7 evaluations' MAE per call equal figure7.csv's rows (what ``roll evaluate`` scored)."""
    from roll_cli.evaluation.figure7 import read_csv

    _open(page, built.report / "models.html")
    rows = read_csv(built.figure7 / "figure7.csv")
    got = page.page.eval_on_selector_all(
        "table[data-roll=evaluations][data-name=figure7] td[data-label]",
        "ts => ts.map(t => [t.closest('tr').firstElementChild.dataset.value, t.dataset.label, t.dataset.value])")
    assert len(got) == len(rows)
    by = {(r.iteration, r.predictor): r.mae_s for r in rows}
    for it, label, value in got:
        assert float(value) == pytest.approx(by[(int(it), label)], abs=5e-7)  # the CSV keeps 6 decimals


# ------------------------------------------------------------------------ behaviour

def test_behaviour_page_models_equal_roll_model(built: Built, page: OpenedPage) -> None:
    from roll_cli.stages.model import learn_model

    _open(page, built.report / "behaviour.html")
    p = page.page
    n, drawn = _rendered_charts(page)
    assert n >= 4 and drawn == n
    widths = _images(page)
    assert widths and all(w > 0 for w in widths)  # the PHHA diagrams (SVG)
    assert p.locator("[data-automaton=place] img.roll-img").count() == 1  # place has modes: one diagram
    link = p.locator("[data-automaton=place] a[download]").first.get_attribute("href")
    assert link is not None
    mine = json.loads((built.report / link).read_text())
    theirs = learn_model("place", built.store).model  # roll model --automaton place
    assert mine == json.loads(json.dumps(theirs))
    # the page's node table shows the model's counts
    for path, nd in theirs["nodes"].items():
        cell = p.locator(f"table[data-roll=phha-node][data-path='{path}'] td[data-value]").first
        assert int(cell.get_attribute("data-value") or -1) == next(iter(nd["outcomes"].values()))["n"]
    page.screenshot("behaviour")


def test_behaviour_tree_collapses(built: Built, page: OpenedPage) -> None:
    _open(page, built.report / "behaviour.html")
    p = page.page
    child = p.locator("details.roll-node[data-path='place/grip']")
    child.scroll_into_view_if_needed()
    assert child.is_visible()
    p.locator("details.roll-node[data-path='place'] > summary").click()
    assert not child.is_visible()
    assert not p.locator("table[data-roll=phha-node][data-path='place']").is_visible()


def test_agenda_findings_equal_roll_agenda(built: Built, page: OpenedPage) -> None:
    from roll_cli.stages.agenda import agenda

    _open(page, built.report / "behaviour.html")
    p = page.page
    theirs = agenda(built.store)  # roll agenda
    assert theirs.findings, "the grip practice runs must give findings"
    rows = p.eval_on_selector_all("table[data-roll=agenda-findings] tr[data-rank]",
                                  "rs => rs.map(r => [r.dataset.rank, r.children[1].innerText, r.children[2].innerText])")
    assert [(int(k), task.split()[-1], ctx) for k, task, ctx in rows] == [
        (f.rank, f.task, f.context) for f in theirs.findings]
    assert theirs.findings[0].task == "grip" and theirs.findings[0].context.endswith("stretch-grip")
    for f in theirs.findings:
        pre = p.locator(f"pre[data-roll=agenda-spec][data-rank='{f.rank}']")
        assert pre.text_content() == f.spec_text  # escaped in the HTML, the same text on the page
        href = p.locator(f"section[data-finding='{f.rank}'] a[download]").get_attribute("href")
        assert href is not None and (built.report / href).read_text() == f.spec_text


# ------------------------------------------------------------------------ figure 7

def _report_md_claims(text: str) -> list[list[str]]:
    lines = text.splitlines()
    i = lines.index("| # | claim | measured | result |")
    out = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        out.append([c.strip() for c in line.strip("|").split("|")])
    return out


def test_figure7_page_claims_equal_report_md(built: Built, page: OpenedPage) -> None:
    from roll_cli.evaluation.figure7 import check_claims, read_csv

    _open(page, built.report / "figure7.html")
    p = page.page
    md = (built.figure7 / "report.md").read_text()
    want = _report_md_claims(md)
    assert len(want) == 6
    got = p.eval_on_selector_all("table[data-roll=figure7-claims] tr[data-claim]", """rs => rs.map(r => [
        r.children[0].innerText, r.children[1].innerText, r.children[2].innerText,
        r.querySelector('[data-result]').dataset.result])""")
    assert got == want
    ratios = p.eval_on_selector_all("table[data-roll=figure7-claims] tr[data-claim]",
                                    "rs => rs.map(r => r.children[4].dataset.value)")
    computed = check_claims(read_csv(built.figure7 / "figure7.csv"), switch_at=1, iterations=2)
    assert [float(r) for r in ratios] == pytest.approx([c.ratio for c in computed], rel=1e-9)
    command = md.splitlines()[2].split("`")[1]
    assert p.locator("[data-roll=figure7-command]").inner_text().strip() == command
    assert p.locator("[data-roll=figure7-differs]").count() == 0
    assert p.locator("table[data-roll=figure7-second-reading] tr[data-claim='3b']").count() == 1
    widths = _images(page)
    assert widths == [960]  # figure7.png (8 x 4.5 in at 120 dpi), copied into the report
    n, drawn = _rendered_charts(page)
    assert n == 1 and drawn == 1
    assert (built.report / "figure7" / "figure7.png").read_bytes() == (built.figure7 / "figure7.png").read_bytes()
    page.screenshot("figure7")


def test_nav_has_figure7_only_with_the_option(built: Built, tmp_path: Path) -> None:
    from roll_cli.report.build import write_report
    from roll_cli.store import open_store

    with open_store(built.store, readonly=True) as st:
        res = write_report(st, tmp_path / "r", policy=OutputPolicy(False, sqlite_files(built.store)))
    assert "figure7" not in res.pages and {"models", "behaviour"} <= set(res.pages)
    assert not (tmp_path / "r" / "figure7.html").exists()
    assert 'href="figure7.html"' not in (tmp_path / "r" / "models.html").read_text()
    assert 'href="figure7.html"' in (built.report / "models.html").read_text()


# ------------------------------------------------------------------------ the data behind the Models page

def test_training_runs_are_found_from_the_store_even_without_the_stored_flag(built: Built, tmp_path: Path) -> None:
    """An evaluation whose meta does not say it (stored by other code, or before the flag): the page's own check of
    its runs against the scored version's training runs still flags it, and only it."""

    from roll_cli.report.pages.models import models_data
    from roll_cli.store import open_store
    from roll_cli.store.schema import evaluations

    db = tmp_path / "copy.db"
    shutil.copyfile(built.store, db)
    with open_store(str(db)) as st:
        with st.engine.begin() as conn:
            for i in built.flagged_evaluations:
                meta = dict(next(e.meta for e in st.evaluations() if e.id == i))
                meta.update(held_out=True, allow_training_runs=False, repeated_training_runs=[], unchecked=[])
                conn.execute(evaluations.update().where(evaluations.c.id == i).values(meta=meta))
        data = models_data(st)
    calls = [e for evals in data.by_name.values() for e in evals]
    flagged = [e for e in calls if e.on_training_runs]
    assert [e.ids for e in flagged] == [list(built.flagged_evaluations)]
    assert not flagged[0].allowed
    assert any("repeats its training run" in line for line in flagged[0].repeats)


def test_calls_are_grouped_and_unknowns_are_said(tmp_path: Path) -> None:
    from roll_cli.report.pages.models import models_data
    from roll_cli.store import open_store

    meta = {"models": {"m": {"problem": "gone", "version": 3}}, "baselines": {"b": "f"}, "plan": "p",
            "seeds": [5, 6]}
    with open_store(str(tmp_path / "s.db")) as st:
        for _call in range(2):  # two identical calls of two runs each: two calls, not one of four
            st.save_evaluation("ev", None, [{"experience": 1, "actual": 2.0, "m": 3.0, "b": 2.5}], meta)
            st.save_evaluation("ev", None, [{"experience": 2, "actual": 4.0, "m": 1.0, "b": 4.0}], meta)
        st.save_evaluation("ev", None, [{"experience": 3, "actual": 1.0, "m": 1.5}], None)  # before revision 0003
        data = models_data(st)
    calls = data.by_name["ev"]
    assert [c.ids for c in calls] == [[1, 2], [3, 4], [5]]
    assert calls[0].scores["m"].mae == pytest.approx(2.0) and calls[0].scores["b"].mae == pytest.approx(0.25)
    assert calls[0].n == 2 and calls[2].scores["m"].mae == pytest.approx(0.5)
    assert not any(c.on_training_runs for c in calls)
    assert any("gone v3 is no longer in the store" in u for u in calls[0].unknown)
    assert any("before schema revision 0003" in u for u in calls[2].unknown)
    assert data.problems == []  # no model stored: the evaluations are still shown


def test_a_classifier_shows_its_accuracy_per_version(tmp_path: Path) -> None:
    import re

    from roll_cli.report.build import write_report
    from roll_cli.store import open_store

    url = str(tmp_path / "s.db")
    with open_store(url) as st:
        for acc in (0.75, 0.875):
            st.save_model("grip_ok", "h", b"PK\x03\x04 not a real model", {"accuracy": acc, "folds": 5.0, "n_train": 8},
                          [], {"kind": "classification", "learner": "sklearn.tree.DecisionTreeClassifier"})
    with open_store(url, readonly=True) as st:
        res = write_report(st, tmp_path / "r", policy=OutputPolicy(False, sqlite_files(url)))
    assert "models" in res.pages and "behaviour" not in res.pages  # no run: nothing to model
    html = (tmp_path / "r" / "models.html").read_text()
    cells = re.findall(r'<tr data-version="(\d+)">.*?data-value="([^"]+)" data-metric="accuracy"', html, re.S)
    assert cells == [("2", "0.875"), ("1", "0.75")]
    assert 'data-metric="mae"' not in html
    assert "cross-validated ACCURACY" in html


def test_the_runs_that_used_a_version_are_listed(built: Built, tmp_path: Path) -> None:
    """``runs.models`` (what a run's learned calls used, and how the version was chosen) per version."""
    from roll_cli.report.pages.models import models_data, ranges
    from roll_cli.store import open_store
    from roll_cli.store.schema import runs

    db = tmp_path / "copy.db"
    shutil.copyfile(built.store, db)
    with open_store(str(db)) as st:
        ids = sorted(r.id for r in st.runs())[:3]
        with st.engine.begin() as conn:
            for rid, chosen in zip(ids, ("pinned", "pinned", "newest"), strict=True):
                version = 1 if chosen == "pinned" else 2
                conn.execute(runs.update().where(runs.c.id == rid).values(models=[
                    {"function": "navigation_time", "model": "navigation_time_natural", "version": version,
                     "chosen": chosen, "calls": 3}]))
        data = models_data(st)
    nat = next(p for p in data.problems if p.name == "navigation_time_natural")
    by = {v.version: v for v in nat.versions}
    assert by[1].used_by == {"pinned": ids[:2]} and by[2].used_by == {"newest": ids[2:]}
    assert by[1].used_text == f"2 runs (2 pinned): {ranges(ids[:2])}"
    other = next(p for p in data.problems if p.name == "navigation_time_artificial")
    assert all(not v.used_by for v in other.versions)
