"""The report's overview, run pages and automata page in a real headless Chromium.

The store comes from real short runs in the pybullet kitchen: two ``roll run`` of
``random-navigation`` (one with its robot-path trace, one with ``--no-trace``), one that
fails (``mode: bogus`` reaches the plan's ``fail``), and a ``roll collect`` of two runs
with ``specs/navigation_time.yaml`` (a campaign). Every page is opened with the network
blocked; the numbers on the pages are compared with the store's.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

from tests.report.conftest import OpenedPage

if TYPE_CHECKING:
    from roll_cli.store import ExperienceStore

ROOT = Path(__file__).resolve().parents[2]
PLAN = ROOT / "plans" / "random_navigation.yaml"
SPEC = ROOT / "specs" / "navigation_time.yaml"


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The store (real runs) and its report."""
    from roll_cli.stages.campaign import CampaignParams, run_campaign
    from roll_cli.stages.report import write_store_report
    from roll_cli.stages.run import run

    d = tmp_path_factory.mktemp("report-pages")
    url = str(d / "store.db")
    run(PLAN, url, args={"n": 3}, seed=0)
    run(PLAN, url, args={"n": 2}, seed=3, trace=False)
    failed = run(PLAN, url, args={"n": 1, "mode": "bogus"}, seed=4)
    assert str(failed.summary.status) == "failed"
    run_campaign(CampaignParams(specs=(str(SPEC),), plan_file=str(PLAN), plan_name=None, world=None,
                                args={"n": 3}, seed=1, runs=2), url)  # what `roll collect` does
    run(PLAN, url, args={"n": 1}, seed=5)  # a sixth run: the first one is not among the newest five
    out = d / "report"
    res = write_store_report(url, out)
    return {"url": url, "out": out, "result": res, "failed_run": failed.run_id}


def _open_store(url: str) -> ExperienceStore:
    from roll_cli.store import open_store

    return open_store(url, readonly=True)


def _table(page: OpenedPage, name: str) -> list[list[str]]:
    """The rows of ``table[data-roll=name]``: each cell's data-value if it has one, else its text."""
    return page.page.eval_on_selector(
        f'table[data-roll="{name}"]',
        "t => Array.from(t.tBodies[0].rows).map(r => Array.from(r.cells).map("
        "c => c.hasAttribute('data-value') ? c.getAttribute('data-value') : c.textContent.trim()))")


def _assert_rendered(page: OpenedPage) -> None:
    """Every chart has plotly's SVG, every image has loaded."""
    p = page.page
    charts = p.eval_on_selector_all(".roll-chart", "els => els.map(e => [e.id, !!e.querySelector('svg.main-svg')])")
    assert charts, "no chart on the page"
    assert all(ok for _id, ok in charts), f"charts without an SVG: {[i for i, ok in charts if not ok]}"
    widths = p.eval_on_selector_all("img", "els => els.map(e => [e.getAttribute('src'), e.complete, e.naturalWidth])")
    assert all(done and w > 0 for _src, done, w in widths), f"images not rendered: {widths}"


def test_overview_numbers_match_the_store(built: dict[str, Any], page: OpenedPage) -> None:
    st = _open_store(built["url"])
    try:
        runs = st.runs()
        campaigns = st.campaigns()
    finally:
        st.close()
    page.block_network()
    page.open(built["out"] / "index.html")
    page.assert_clean()
    _assert_rendered(page)
    p = page.page
    assert p.get_attribute('[data-roll-total="runs"]', "data-value") == str(len(runs)) == "6"
    acts = sum(r.n_experiences for r in runs)
    assert p.get_attribute('[data-roll-total="activations"]', "data-value") == str(acts)
    # success rates per plan and world
    rows = _table(page, "success")
    assert len(rows) == 1
    plan, world, n, ok, bad, err, inc, rate = rows[0]
    assert (plan, world) == ("random-navigation", "kitchen")
    assert int(n) == 6 and int(ok) == sum(1 for r in runs if str(r.status) == "succeeded") == 5
    assert int(bad) == 1 and int(err) == 0 and int(inc) == 0
    assert float(rate) == pytest.approx(5 / 6)
    # which command made each run
    assert {c.replace("roll ", ""): int(v) for c, v in _table(page, "commands")} == \
        dict(Counter(r.command for r in runs)) == {"run": 4, "collect": 2}
    # the campaign
    camp = _table(page, "campaigns")
    assert [int(camp[0][0]), int(camp[0][3]), int(camp[0][4])] == [campaigns[0].id, 2, 2]
    # the newest runs, each linked to its page
    recent = _table(page, "recent-runs")
    assert [int(r[0]) for r in recent] == [r.id for r in runs]
    assert [int(r[6]) for r in recent] == [r.n_experiences for r in runs]
    hrefs = p.eval_on_selector_all('table[data-roll="recent-runs"] a', "as => as.map(a => a.getAttribute('href'))")
    assert hrefs == [f"runs/{r.id}.html" for r in runs]
    page.screenshot("overview")


def test_every_run_page_is_clean_and_its_timeline_has_one_bar_per_task(built: dict[str, Any],
                                                                       page: OpenedPage) -> None:
    st = _open_store(built["url"])
    try:
        runs = st.runs()
        n_tasks = {r.id: st.task_count(r.id) for r in runs}
        per_run = {r.id: st.experience_counts(r.id) for r in runs}
    finally:
        st.close()
    page.block_network()
    p = page.page
    for r in runs:
        page.open(built["out"] / "runs" / f"{r.id}.html")
        page.assert_clean()
        _assert_rendered(page)
        assert n_tasks[r.id] > 0
        # the "tasks" trace: as many data points as task rows, and as many bars drawn
        counted = p.evaluate(f"""() => {{
            const gd = document.getElementById('timeline-{r.id}');
            const i = gd.data.findIndex(t => t.name === 'tasks');
            const g = Array.from(gd.querySelectorAll('.barlayer g.trace'))
                .find(g => g.__data__ && g.__data__[0] && g.__data__[0].trace.name === 'tasks');
            return [gd.data[i].x.length, g ? g.querySelectorAll('g.point path').length : -1,
                    gd.data.filter(t => t.name === 'tasks').length];
        }}""")
        assert counted == [n_tasks[r.id], n_tasks[r.id], 1], (r.id, counted)
        # one lane per automaton, with its activations
        lanes = p.evaluate(f"""() => Object.fromEntries(document.getElementById('timeline-{r.id}').data
            .filter(t => t.name !== 'tasks').map(t => [t.name, t.x.length]))""")
        assert lanes == per_run[r.id]
        assert p.get_attribute('[data-name="tasks"]', "data-value") == str(n_tasks[r.id])
        assert p.get_attribute('[data-name="activations"]', "data-value") == str(r.n_experiences)
        # the tree holds every task
        assert p.locator("[data-roll=tree] [data-task]").count() == n_tasks[r.id]
    page.screenshot("run")


def test_failed_run_marks_its_failure(built: dict[str, Any], page: OpenedPage) -> None:
    page.block_network()
    page.open(built["out"] / "runs" / f"{built['failed_run']}.html")
    page.assert_clean()
    p = page.page
    assert "bad-argument" in p.inner_text("[data-roll=failure]")
    failed = p.locator('[data-roll=tree] [data-status="failed"]')
    assert failed.count() >= 2  # the fail step and every task it failed up to the root
    assert p.locator('[data-roll=tree] [data-status="failed"] .failed').count() >= 1
    colours = p.evaluate(f"""() => {{
        const gd = document.getElementById('timeline-{built['failed_run']}');
        return gd.data.find(t => t.name === 'tasks').marker.color; }}""")
    assert "#d64c4c" in colours
    page.screenshot("run-failed")


def test_collapsing_a_tree_node_hides_its_children(built: dict[str, Any], page: OpenedPage) -> None:
    st = _open_store(built["url"])
    try:
        rid = st.runs()[-1].id  # the first run: 3 navigations with their trace
    finally:
        st.close()
    page.block_network()
    page.open(built["out"] / "runs" / f"{rid}.html")
    p = page.page
    loop = p.locator('[data-roll=tree] details.roll-node[data-task]').nth(1)
    inner = loop.locator(":scope > [data-task]")
    assert inner.count() > 0
    assert inner.first.is_visible()
    loop.locator(":scope > summary").click()
    assert loop.get_attribute("open") is None
    assert not any(inner.nth(i).is_visible() for i in range(inner.count()))
    loop.locator(":scope > summary").click()
    assert inner.first.is_visible()
    page.assert_clean()


def test_driven_path_is_the_trace_and_a_run_without_one_shows_only_end_poses(built: dict[str, Any],
                                                                           page: OpenedPage) -> None:
    st = _open_store(built["url"])
    try:
        runs = st.runs()
        traced = runs[-1]
        untraced = runs[-2]
        track = st.pose_track(traced.id, ["robot-path"])
        assert st.pose_track(untraced.id, ["robot-path"]) == []
    finally:
        st.close()
    page.block_network()
    p = page.page
    page.open(built["out"] / "runs" / f"{traced.id}.html")
    _assert_rendered(page)
    line = p.evaluate(f"""() => document.getElementById('path-{traced.id}').data
        .filter(t => t.mode === 'lines').map(t => t.x.map((x, i) => [x, t.y[i]]))""")
    assert len(line) == 1 and line[0] == [list(xy) for xy in track]
    assert p.locator("img.roll-img").count() == 0  # no map beside the chart: the map is under the path
    page.open(built["out"] / "runs" / f"{untraced.id}.html")
    page.assert_clean()
    modes = p.evaluate(f"() => document.getElementById('path-{untraced.id}').data.map(t => [t.mode, t.x.length])")
    assert modes == [["markers+text", 2]]  # two navigations, no line between them
    assert "no trace" in p.inner_text("body")


def _kitchen_extents() -> tuple[float, float, float, float]:
    """The kitchen's map extents as the world's own drawer sets them (its axes limits)."""
    from roll_cli.world.kitchen.layout import find_world_files, load_layout
    from roll_cli.world.kitchen.render import draw_map

    (layout,) = find_world_files("kitchen")
    ax = draw_map(load_layout(layout)).axes[0]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    return x0, x1, y0, y1


def test_an_old_run_is_drawn_on_the_world_map(built: dict[str, Any], page: OpenedPage) -> None:
    """F1: the oldest run (not among the newest five) has the world's map under its path
    chart, at the world's metric extents, and the map's pixels are where the metres are."""
    from PIL import Image

    from roll_cli.world.kitchen.layout import find_world_files, load_layout

    st = _open_store(built["url"])
    try:
        runs = st.runs()
        old = runs[-1]
        assert old.id not in {r.id for r in runs[:5]}
        track = st.pose_track(old.id, ["robot-path"])
        (layout,) = find_world_files(old.world)
    finally:
        st.close()
    assert len(track) > 2
    x0, x1, y0, y1 = _kitchen_extents()
    page.block_network()
    page.open(built["out"] / "runs" / f"{old.id}.html")
    page.assert_clean()
    _assert_rendered(page)
    p = page.page
    fig = p.evaluate(f"""() => {{ const gd = document.getElementById('path-{old.id}');
        return {{images: gd.layout.images, lines: gd.data.filter(t => t.mode === 'lines')
                 .map(t => t.x.map((x, i) => [x, t.y[i]]))}}; }}""")
    assert len(fig["images"]) == 1
    img = fig["images"][0]
    assert (img["x"], img["y"]) == (pytest.approx(x0), pytest.approx(y1))
    assert (img["sizex"], img["sizey"]) == (pytest.approx(x1 - x0), pytest.approx(y1 - y0))
    assert (img["xref"], img["yref"], img["layer"]) == ("x", "y", "below")
    assert fig["lines"] == [[list(xy) for xy in track]]
    # plotly drew it, and the file loaded from file:// with the network blocked
    href = p.get_attribute(f"#path-{old.id} svg image", "href")
    assert href == img["source"] and href.startswith("../assets/map-") and href.endswith(".png")
    size = p.evaluate("""src => new Promise(ok => { const i = new Image(); i.onload = () => ok([i.naturalWidth,
        i.naturalHeight]); i.onerror = () => ok(null); i.src = src; })""", href)
    assert size is not None and size[0] > 300
    # pixel <-> metre: square pixels, a wall pixel is the wall's grey, outside the room is white
    with Image.open((built["out"] / "runs" / href).resolve()) as im:
        rgb = im.convert("RGB")
        w, h = rgb.size
        assert [w, h] == size
        assert w / h == pytest.approx((x1 - x0) / (y1 - y0), rel=0.01)
        room = load_layout(layout).room

        def at(x: float, y: float) -> tuple[int, int, int]:
            return rgb.getpixel((int((x - x0) / (x1 - x0) * w), int((y1 - y) / (y1 - y0) * h)))

        t = room.wall_thickness
        assert all(abs(c - 77) <= 3 for c in at(room.width + t / 2, room.depth / 2))  # the east wall
        assert all(abs(c - 77) <= 3 for c in at(room.width / 2, room.depth + t / 2))  # the north wall
        assert at(x0 + 0.1, y0 + 0.1) == (255, 255, 255)  # outside the walls
    p.locator(f"#path-{old.id}").scroll_into_view_if_needed()
    page.screenshot("run-old-on-map")  # the path on the map, for a person to look at


def test_automata_page_counts_and_export(built: dict[str, Any], page: OpenedPage) -> None:
    st = _open_store(built["url"])
    try:
        by = st.stats().by_automaton
        nav_rows = len(st.flatten("navigation")[1])
    finally:
        st.close()
    page.block_network()
    page.open(built["out"] / "automata.html")
    page.assert_clean()
    _assert_rendered(page)
    rows = _table(page, "automata")
    assert {r[0]: int(r[1]) for r in rows} == dict(by)
    assert by["navigation"] == 6 and by["robot-path"] == 5
    p = page.page
    assert p.locator(".roll-automaton").count() == len(by)
    hrefs = p.eval_on_selector_all("a.roll-export", "as => as.map(a => a.getAttribute('href'))")
    assert len(hrefs) == len(by)
    nav_csv = next(h for h in hrefs if "navigation" in h and "robot" not in h)
    with open(built["out"] / nav_csv, newline="", encoding="utf-8") as fh:
        table = list(csv.reader(fh))
    assert len(table) - 1 == nav_rows == 6
    assert table[0][:3] == ["id", "run_id", "parent_id"]
    page.screenshot("automata")


def test_runs_list_and_json_result(built: dict[str, Any], page: OpenedPage) -> None:
    page.block_network()
    page.open(built["out"] / "runs.html")
    page.assert_clean()
    rows = _table(page, "runs")
    assert len(rows) == 6
    manifest = json.loads((built["out"] / ".roll-report.json").read_text())
    assert "runs.html" in manifest["files"] and "assets/plotly.min.js" in manifest["files"]
    assert all((built["out"] / f).is_file() for f in manifest["files"])
    page.screenshot("runs")


def test_a_large_tree_folds_below_the_second_level_except_on_the_way_to_a_failure() -> None:
    from roll_cli.report.data import TaskRow
    from roll_cli.report.pages.runs import task_tree, tree_events

    def task(i: int, parent: int | None, status: str = "succeeded") -> TaskRow:
        return TaskRow(i, parent, f"/t{i}", "seq", f"t{i}", None, status, None, None, 0.0, 1.0)

    # 1 -> 2 -> (3 -> 4 -> 5 failed) and (6 -> 7 -> 8), then 100 leaves under 2
    rows = [task(1, None, "failed"), task(2, 1, "failed"), task(3, 2, "failed"), task(4, 3, "failed"),
            task(5, 4, "failed"), task(6, 2), task(7, 6), task(8, 7)]
    rows += [task(i, 2) for i in range(9, 109)]
    roots, cut = task_tree(rows)
    assert cut == 0
    events = tree_events(roots)
    expanded = {n.task.task_id: e for ev, n, e in events if ev == "open" and n is not None}
    assert expanded == {1: True, 2: True, 3: True, 4: True, 6: False, 7: False}
    assert sum(1 for ev, _n, _e in events if ev == "open") == sum(1 for ev, _n, _e in events if ev == "close")
    assert sum(1 for ev, _n, _e in events if ev != "close") == len(rows)  # every task is in the page
    assert all(e for ev, _n, e in tree_events(roots, open_all=True) if ev == "open")


def test_report_file_names_stay_inside_the_report() -> None:
    from roll_cli.core.outputs import OutputError
    from roll_cli.report.context import check_rel, root_of

    for bad in ("", "../x.html", "a/../../x", "/etc/passwd", "a//b", "./a", "a\\b"):
        with pytest.raises(OutputError):
            check_rel(bad)
    assert root_of("index.html") == "" and root_of("runs/3.html") == "../"
