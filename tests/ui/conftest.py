"""Browser tests: the built frontend, a real ``driftnav serve --local-admin``, and Debian's
chromium driven by Python Playwright (``/usr/bin/chromium``; no downloaded browser).

``make test`` builds the frontend and installs chromium first. Run these alone with::

    npm run build --prefix frontend && .venv/bin/python -m pytest tests/ui

Screenshots go to ``$DRIFTNAV_ARTIFACTS`` or ``tests/ui/artifacts`` (ignored by git).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.support.uitools import CHROMIUM, CHROMIUM_ARGS, DIST, LAPTOP, PageWatch, Server, UiServer

# The dashboard tests want fleet events derived promptly.
SERVER_ENV = {"DRIFTNAV_DERIVE_INTERVAL_S": "0.5", "DRIFTNAV_SEED_DEMO": "true"}
QUIET = ("DRIFTNAV_DATABASE_URL", "DRIFTNAV_DASK_SCHEDULER", "DRIFTNAV_TILE_URL")


@pytest.fixture(scope="session")
def ui_server() -> Iterator[UiServer]:
    """A real server on SQLite (temporary data directory, free port) serving the built
    frontend (``frontend/dist``, or ``$DRIFTNAV_FRONTEND_DIR`` when set), with the demo
    mission seeded; its solves may still be running."""
    dist = Path(os.environ.get("DRIFTNAV_FRONTEND_DIR") or DIST).resolve()
    if not (dist / "index.html").is_file():
        pytest.fail(
            f"{dist / 'index.html'} is missing: run `npm run build --prefix frontend` "
            "(or `make install`) before the browser tests"
        )
    with pytest.MonkeyPatch.context() as env:
        for name in QUIET:
            env.delenv(name, raising=False)
        for name, value in {**SERVER_ENV, "DRIFTNAV_FRONTEND_DIR": str(dist)}.items():
            env.setenv(name, value)
        server = Server(None)
        server.__enter__()
    try:
        token = server.wait_ready(timeout=90)
        with httpx.Client(
            base_url=f"{server.base}/api/v1",
            headers={"Authorization": f"Bearer {token}"},
            timeout=30,
        ) as client:
            yield UiServer(server, server.base, token, client)
    finally:
        server.__exit__()


@pytest.fixture(scope="module")
def browser():
    """One chromium per module, not per session: Playwright's sync API keeps an asyncio loop
    running in this thread while it is open, and a later test of the same worker that calls
    ``asyncio.run`` (the e2e emulator) would fail with 'cannot be called from a running event
    loop'."""
    if not CHROMIUM.is_file():
        pytest.fail(f"{CHROMIUM} is missing: `apt-get install -y chromium` (make test does)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
        )
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def page_watch() -> PageWatch:
    return PageWatch()


@pytest.fixture
def new_page(browser, page_watch):
    """Makes pages in fresh contexts (``viewport`` as given), each watched by ``page_watch``;
    at teardown the test fails if any did something in ``PageWatch.problems``."""
    contexts = []

    def make(viewport: dict[str, int] = LAPTOP):
        context = browser.new_context(viewport=viewport, device_scale_factor=1)
        contexts.append(context)
        page = context.new_page()
        page_watch.attach(page)
        return page

    yield make
    for context in contexts:
        context.close()
    problems = page_watch.problems()
    assert not problems, "the page misbehaved:\n" + "\n".join(problems)


@pytest.fixture
def page(new_page):
    """A fresh 1366×768 page (see ``new_page``)."""
    return new_page()


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    chosen = os.environ.get("DRIFTNAV_ARTIFACTS")
    path = Path(chosen) if chosen else Path(__file__).parent / "artifacts"
    path.mkdir(parents=True, exist_ok=True)
    if not chosen:  # self-ignoring: nothing in tests/ui/artifacts is ever tracked
        (path / ".gitignore").write_text("*\n")
    return path
