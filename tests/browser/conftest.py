"""Fixtures for the browser test of the built book: a local web server and headless Chromium.

The test drives Debian's ``chromium`` package with Playwright's Python driver through
``executable_path`` (Playwright's own browser download cannot run here). It is opt-in:
``make test-browser`` sets ``MBRL_BROWSER_TESTS=1``; a plain ``pytest tests`` skips it with
a visible reason. Once opted in, a missing book build or a missing or broken Chromium is a
test FAILURE with a message saying what to do, never a silent skip.
"""

from __future__ import annotations

import functools
import os
import shutil
import sys
import threading
from collections.abc import Iterator
from http.server import ThreadingHTTPServer
from pathlib import Path

import pytest

BOOK_ROOT = Path(__file__).resolve().parents[2]
HTML_DIR = BOOK_ROOT / "_build" / "html"
SCREENSHOT_DIR = Path(__file__).resolve().parent / "screenshots"
OPT_IN_VAR = "MBRL_BROWSER_TESTS"

# The Chromium binaries, flags and quiet file server that `make pdf` uses too (book/_ext/book_pdf.py).
sys.path.insert(0, str(BOOK_ROOT / "book" / "_ext"))
from book_pdf import CHROMIUM_ARGS, CHROMIUM_CANDIDATES, QuietHandler  # noqa: E402

VIEWPORT = {"width": 1280, "height": 900}
# A phone held upright (the width of an iPhone 12-15); the theme switches to its drawer layout
# below 992 px.
PHONE_VIEWPORT = {"width": 390, "height": 844}
WIDTHS = {"desktop": VIEWPORT, "phone": PHONE_VIEWPORT}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the browser tests unless ``MBRL_BROWSER_TESTS=1`` (``make test-browser`` sets it)."""
    if os.environ.get(OPT_IN_VAR) == "1":
        return
    skip = pytest.mark.skip(
        reason=f"browser test of the built book: run `make test-browser` (or set {OPT_IN_VAR}=1)"
    )
    here = Path(__file__).resolve().parent
    for item in items:
        if here in Path(str(item.fspath)).resolve().parents:
            item.add_marker(skip)


def find_chromium() -> str:
    """Path of the Chromium binary to drive; fails the test with install advice if none."""
    override = os.environ.get("CHROMIUM_PATH")
    candidates = (override,) if override else CHROMIUM_CANDIDATES
    for candidate in candidates:
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    on_path = None if override else shutil.which("chromium")
    if on_path:
        return on_path
    pytest.fail(
        "Chromium not found (looked for "
        + ", ".join(c for c in candidates if c)
        + "). Install Debian's package: `apt-get install -y chromium` as root "
        "(`make test-browser` does it when run as root), or set CHROMIUM_PATH.",
        pytrace=False,
    )


@pytest.fixture(scope="session")
def html_dir() -> Path:
    """The built book (``_build/html``); fails if it has not been built."""
    if not (HTML_DIR / "index.html").is_file():
        pytest.fail(
            f"The book is not built: {HTML_DIR / 'index.html'} is missing. "
            "Run `make test-browser` (it builds the book first) or `make book`.",
            pytrace=False,
        )
    return HTML_DIR


@pytest.fixture(scope="session")
def base_url(html_dir: Path) -> Iterator[str]:
    """Serve the built book on 127.0.0.1 at a free port, in a daemon thread."""
    handler = functools.partial(QuietHandler, directory=str(html_dir))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, name="book-http", daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    """Headless Debian Chromium driven by Playwright; fails with a clear message if it cannot start."""
    try:
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import sync_playwright
    except ImportError as err:
        pytest.fail(
            f"Playwright's Python package is missing ({err}); it is pinned in requirements.txt: "
            "run `make venv`.",
            pytrace=False,
        )
    executable = find_chromium()
    with sync_playwright() as pw:
        try:
            chromium = pw.chromium.launch(
                executable_path=executable, args=CHROMIUM_ARGS, headless=True, timeout=60_000
            )
        except PlaywrightError as err:
            pytest.fail(
                f"Chromium at {executable} did not start under Playwright: {err}",
                pytrace=False,
            )
        try:
            yield chromium
        finally:
            chromium.close()


def _window_context(browser, window: str) -> Iterator[object]:
    """A fresh context of one of the WIDTHS, named by ``context.window``; closed afterwards."""
    ctx = browser.new_context(viewport=WIDTHS[window])
    ctx.window = window
    try:
        yield ctx
    finally:
        ctx.close()


@pytest.fixture(params=sorted(WIDTHS))
def context(request, browser) -> Iterator[object]:
    """A fresh browser context (no cache, no stored theme mode), once desktop- and once phone-sized.

    ``context.window`` names the width ("desktop" or "phone") for the test.
    """
    yield from _window_context(browser, request.param)


@pytest.fixture
def phone_context(browser) -> Iterator[object]:
    """A fresh browser context of a phone's width only, for tests of the phone layout."""
    yield from _window_context(browser, "phone")


def pytest_configure(config: pytest.Config) -> None:
    """Clear the screenshots of an earlier browser run, once per run: in the controlling
    process, before any worker starts (``make test-browser`` runs two pytest-xdist workers,
    each with its own Chromium; a worker clearing the folder could delete the other's shots).
    A page dropped from the toc so leaves no stale shot."""
    if os.environ.get(OPT_IN_VAR) != "1" or hasattr(config, "workerinput"):
        return
    SCREENSHOT_DIR.mkdir(parents=True, exist_ok=True)
    for old in SCREENSHOT_DIR.glob("*.png"):
        old.unlink()


@pytest.fixture(scope="session")
def screenshot_dir() -> Path:
    """Folder for the full-page screenshots (git-ignored test artifacts)."""
    SCREENSHOT_DIR.mkdir(parents=True, exist_ok=True)
    return SCREENSHOT_DIR
