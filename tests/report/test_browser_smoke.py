"""The browser fixtures themselves, on tiny pages written here: a clean page passes, and each thing the report tests
rely on catching (console errors, page errors, missing files, network requests, a blank screenshot) is caught."""

from __future__ import annotations

import base64
import io
from pathlib import Path

import pytest

from tests.report.conftest import OpenedPage


def _png_data_uri() -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (40, 20), (200, 30, 30)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _write(tmp_path: Path, name: str, body: str) -> Path:
    p = tmp_path / name
    p.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>{name}</title></head>"
                 f"<body>{body}</body></html>", encoding="utf-8")
    return p


GOOD_BODY = (
    "<h1>roll smoke page</h1>"
    "<img id='dot' alt='dot' src='{png}'>"
    "<img id='local' alt='local' src='local.png'>"
    "<svg id='chart' width='300' height='120' xmlns='http://www.w3.org/2000/svg'>"
    "<rect x='10' y='10' width='80' height='100' fill='steelblue'/>"
    "<rect x='110' y='50' width='80' height='60' fill='orange'/>"
    "<circle cx='250' cy='60' r='40' fill='green'/></svg>"
)


def test_clean_page_renders_and_passes(page: OpenedPage, tmp_path: Path) -> None:
    from PIL import Image

    Image.new("RGB", (8, 8), (0, 0, 255)).save(tmp_path / "local.png")
    html = _write(tmp_path, "good.html", GOOD_BODY.format(png=_png_data_uri()))
    page.block_network()
    page.open(html)
    page.assert_clean()
    assert page.console_errors == [] and page.failed_requests == []
    widths = page.page.eval_on_selector_all("img", "els => els.map(e => [e.id, e.complete, e.naturalWidth])")
    assert widths == [["dot", True, 40], ["local", True, 8]]
    assert page.page.locator("svg#chart rect").count() == 2
    assert page.page.locator("svg#chart circle").count() == 1
    shot = page.screenshot("smoke-good")
    assert shot.is_file() and shot.suffix == ".png"
    with Image.open(shot) as im:
        assert im.size == (1280, 800)


def test_broken_page_is_reported(page: OpenedPage, tmp_path: Path) -> None:
    html = _write(
        tmp_path,
        "broken.html",
        "<p>broken</p><img id='gone' alt='gone' src='missing.png'>"
        "<script>console.error('deliberate console error');</script>"
        "<script>undefinedFunctionCall();</script>",
    )
    page.open(html)
    errors = "\n".join(page.console_errors)
    assert "deliberate console error" in errors
    assert "undefinedFunctionCall" in errors  # the uncaught ReferenceError, as a page error
    assert page.failed_requests == [(tmp_path / "missing.png").as_uri()]
    with pytest.raises(AssertionError) as exc:
        page.assert_clean()
    msg = str(exc.value)
    assert "deliberate console error" in msg and "missing.png" in msg and "undefinedFunctionCall" in msg


def test_network_is_blocked_and_counted(page: OpenedPage, tmp_path: Path) -> None:
    html = _write(
        tmp_path,
        "cdn.html",
        "<p>uses a CDN</p><script src='https://cdn.example.invalid/lib.js'></script>"
        "<img alt='remote' src='http://198.51.100.7/pic.png'>",
    )
    page.block_network()
    page.open(html)
    assert sorted(page.failed_requests) == ["http://198.51.100.7/pic.png", "https://cdn.example.invalid/lib.js"]
    with pytest.raises(AssertionError, match="cdn.example.invalid"):
        page.assert_clean()


def test_blank_screenshot_is_caught(page: OpenedPage, tmp_path: Path) -> None:
    html = _write(tmp_path, "blank.html", "")
    page.open(html)
    page.assert_clean()  # an empty page is clean; it is only blank
    with pytest.raises(AssertionError, match="blank"):
        page.screenshot("smoke-blank")
    body = _write(tmp_path, "body.html", "<style>body{margin:0}</style>" + GOOD_BODY.format(png=_png_data_uri()))
    page.open(body)
    page.screenshot("smoke-content")  # the same check passes a page with content below the top


def test_a_page_with_only_a_nav_bar_is_blank(page: OpenedPage, tmp_path: Path) -> None:
    """F8: a nav bar over a white page has two colours and more, but nothing below it: blank."""
    nav = ("<nav style='margin:0;padding:12px 24px;background:#243b53;font:15px sans-serif'>"
           + " ".join(f"<a style='color:#fff' href='#'>page {i}</a>" for i in range(8)) + "</nav>")
    html = _write(tmp_path, "nav-only.html", nav)
    page.open(html)
    page.assert_clean()
    with pytest.raises(AssertionError, match="blank below the top"):
        page.screenshot("smoke-nav-only")


def test_screenshot_name_stays_in_its_directory(page: OpenedPage, tmp_path: Path) -> None:
    page.open(_write(tmp_path, "x.html", "<h1>x</h1>"))
    for bad in ("../escape", "a/b", "", ".hidden"):
        with pytest.raises(ValueError):
            page.screenshot(bad)
