"""Browser fixtures: a real headless Chromium (Debian's ``chromium``) driven through Playwright for Python.

Playwright's own browser download cannot work on these machines, so the browser is launched from the system
Chromium (``executable_path``; ``ROLL_CHROMIUM`` overrides the path). The tests skip, with the reason, when
Chromium or Playwright is missing, and fail instead when ``ROLL_REQUIRE_BROWSER=1`` (``.ci/run`` sets it).

``page`` gives an :class:`OpenedPage`: open a generated file, then assert no console errors and no failed
requests, and save 1280x800 screenshots (one per name, kept under pytest's tmp dir; the paths are listed at the
end of the session) that are checked not to be blank: below the nav bar, enough distinct colours and enough pixels
that are not the background (:func:`_content`).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:  # playwright is imported lazily: without it the tests skip (or fail in CI)
    from playwright.sync_api import Browser, ConsoleMessage, Page, Request, Response, Route

CHROMIUM = os.environ.get("ROLL_CHROMIUM", "/usr/bin/chromium")
WIDTH, HEIGHT = 1280, 800
_SHOTS = pytest.StashKey[list[Path]]()


def _unavailable(why: str) -> None:
    if os.environ.get("ROLL_REQUIRE_BROWSER") == "1":
        pytest.fail(f"ROLL_REQUIRE_BROWSER=1 but {why}")
    pytest.skip(f"{why}; set ROLL_REQUIRE_BROWSER=1 to fail instead")


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    """A headless Chromium for the whole session, launched from the system Chromium."""
    try:
        from playwright.sync_api import Error, sync_playwright
    except ImportError:
        _unavailable("playwright is not installed (pip install -e '.[dev]')")
    exe = shutil.which(CHROMIUM)
    if exe is None:
        _unavailable(f"Chromium is not at {CHROMIUM} (apt-get install -y chromium)")
    pw = sync_playwright().start()
    try:
        # chromium_sandbox=False (Playwright's default, said explicitly): it passes --no-sandbox, which Chromium
        # needs when it runs as root, as it does in CI containers.
        b = pw.chromium.launch(executable_path=exe, headless=True, chromium_sandbox=False)
    except Error as exc:
        pw.stop()
        _unavailable(f"Chromium at {exe} did not start: {str(exc).splitlines()[0][:200]}")
    try:
        yield b
    finally:
        b.close()
        pw.stop()


@pytest.fixture(scope="session")
def screenshot_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where this session's screenshots go (a test artefact under pytest's tmp dir)."""
    return tmp_path_factory.mktemp("screenshots")


class OpenedPage:
    """A Playwright page at 1280x800 that records what went wrong while it was open."""

    def __init__(self, page: Page, shots: Path, saved: list[Path]) -> None:
        self.page = page
        self.console_errors: list[str] = []
        self.failed_requests: list[str] = []
        self._why: list[str] = []  # one line per failed request, in the same order, for assert_clean's message
        self._shots = shots
        self._saved = saved
        self._inflight: set[Request] = set()
        page.on("request", self._inflight.add)
        page.on("requestfinished", self._inflight.discard)
        page.on("console", self._on_console)
        page.on("pageerror", self._on_page_error)
        page.on("requestfailed", self._on_request_failed)
        page.on("response", self._on_response)

    def _on_console(self, msg: ConsoleMessage) -> None:
        if msg.type == "error":
            loc = msg.location
            where = f" ({loc.get('url', '')}:{loc.get('lineNumber', '')})" if loc and loc.get("url") else ""
            self.console_errors.append(f"console.error: {msg.text}{where}")

    def _on_page_error(self, exc: Exception) -> None:
        self.console_errors.append(f"page error: {exc}")

    def _fail(self, url: str, why: str) -> None:
        self.failed_requests.append(url)
        self._why.append(f"{url}: {why}")

    def _on_request_failed(self, request: Request) -> None:
        self._inflight.discard(request)
        self._fail(request.url, request.failure or "failed")

    def _on_response(self, response: Response) -> None:
        if response.status >= 400:
            self._fail(response.url, f"HTTP {response.status}")

    def block_network(self) -> None:
        """Abort every request that is not ``file://`` (or an inline ``data:`` URI); each counts as failed.

        Call it before :meth:`open`: the report must work with no network."""

        def handle(route: Route) -> None:
            if route.request.url.startswith(("file://", "data:")):
                route.continue_()
            else:
                route.abort("blockedbyclient")  # Playwright then reports it through "requestfailed"

        self.page.route("**/*", handle)

    def open(self, path: Path, *, timeout: float = 30.0) -> None:
        """Go to ``path`` (a local file), wait for the load event and then until no request
        has been in flight for 0.5 s (every request the page made finished or failed).

        The requests are counted here, from Playwright's request events, rather than with
        ``wait_for_load_state("networkidle")``: Chromium's own network-idle signal never comes
        for a page whose plotly chart has a layout image (the map under a run's path), though
        every request of it has finished."""
        import time

        self.page.goto(Path(path).resolve().as_uri(), wait_until="load")
        deadline = time.monotonic() + timeout
        quiet_since = time.monotonic()
        while True:
            self.page.wait_for_timeout(100)  # lets Playwright deliver the page's events
            now = time.monotonic()
            if self._inflight:
                quiet_since = now
            elif now - quiet_since >= 0.5:
                return
            if now > deadline:
                pending = ", ".join(sorted(r.url for r in self._inflight))
                raise AssertionError(f"requests still in flight after {timeout:g} s: {pending}")

    def assert_clean(self) -> None:
        """No console errors, no page errors, no failed requests (else one assertion listing them all)."""
        problems = self.console_errors + [f"request failed: {w}" for w in self._why]
        assert not problems, f"{len(problems)} problem(s) in {self.page.url}:\n" + "\n".join(problems)

    def screenshot(self, name: str) -> Path:
        """Save the 1280x800 viewport as ``<name>.png`` in the session's screenshot dir and assert it is not blank.

        A later screenshot with the same name replaces the earlier one (one kept per page type)."""
        if not name or "/" in name or "\\" in name or name.startswith("."):
            raise ValueError(f"screenshot name must be a plain file stem, got {name!r}")
        out = self._shots / f"{name}.png"
        self.page.screenshot(path=str(out), full_page=False)
        colours, content, size = _content(out)
        assert size == (WIDTH, HEIGHT), f"{out}: screenshot is {size}, not 1280x800"
        assert colours >= MIN_COLOURS and content >= MIN_CONTENT, (
            f"{out}: screenshot is blank below the top {NAV_PX} px (the nav bar): {colours} distinct colour(s), "
            f"{content:.2%} of the pixels not the background (not blank: at least {MIN_COLOURS} colours and "
            f"{MIN_CONTENT:.0%})")
        if out not in self._saved:
            self._saved.append(out)
        return out


#: The top of a screenshot left out of the blank check: the report's nav bar (about 45 px at 1280 px wide).
NAV_PX = 64
#: Not blank: at least this many distinct colours below the nav bar (text alone, anti-aliased, has dozens) ...
MIN_COLOURS = 8
#: ... and at least this fraction of the pixels below it not the background colour (its most common one).
MIN_CONTENT = 0.01


def _content(png: Path) -> tuple[int, float, tuple[int, int]]:
    """How much is drawn in ``png`` below the top :data:`NAV_PX` rows: its distinct colours, and the fraction of
    its pixels that are not the background (the most common colour); and the image's size. A nav bar over a white
    page has colours, but nothing below it."""
    from PIL import Image  # pillow: a dependency of matplotlib

    with Image.open(png) as im:
        rgb = im.convert("RGB")
        w, h = rgb.size
        body = rgb.crop((0, min(NAV_PX, h - 1), w, h))
        n = body.size[0] * body.size[1]
        colours = body.getcolors(maxcolors=n) or []  # every (count, colour): at most n of them
        background = max(colours)[0] if colours else n
        return len(colours), 1.0 - background / n, rgb.size


@pytest.fixture
def page(browser: Browser, screenshot_dir: Path, request: pytest.FixtureRequest) -> Iterator[OpenedPage]:
    """A fresh browser context and page at 1280x800 per test, closed after it."""
    ctx = browser.new_context(viewport={"width": WIDTH, "height": HEIGHT})
    try:
        saved = request.config.stash.setdefault(_SHOTS, [])
        yield OpenedPage(ctx.new_page(), screenshot_dir, saved)
    finally:
        ctx.close()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter, config: pytest.Config) -> None:
    """List the screenshots this session kept, so a person can look at them."""
    shots = config.stash.get(_SHOTS, [])
    if shots:
        terminalreporter.write_sep("-", f"{len(shots)} browser screenshot(s) kept")
        for p in shots:
            terminalreporter.write_line(str(p))
