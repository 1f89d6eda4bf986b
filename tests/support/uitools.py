"""Helpers for the browser tests: the real server they talk to and what a page may not do.

The server is ``bench/_server.py``'s :class:`Server` (``driftnav serve --local-admin`` in a
temporary data directory on a free loopback port, always stopped), loaded by path because
``bench/`` is a directory of scripts, not a package.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

import httpx

ROOT = Path(__file__).resolve().parents[2]
DIST = ROOT / "frontend" / "dist"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
LAPTOP = {"width": 1366, "height": 768}
TABLET = {"width": 820, "height": 1180}
LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}


def _bench_server():
    name = "driftnav_bench_server"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / "_server.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


Server = _bench_server().Server
wait_solved = _bench_server().wait_solved


@dataclass
class UiServer:
    """The running service as the browser sees it."""

    server: object  # bench/_server.py Server
    base_url: str
    token: str
    client: httpx.Client  # base_url .../api/v1, admin token on every request

    def wait_solved(self, timeout: float = 240.0) -> None:
        """Wait until the demo's solves are done (the emulator and the contours need them)."""
        headers = {"Authorization": f"Bearer {self.token}"}
        with httpx.Client(base_url=self.base_url, headers=headers, timeout=30) as client:
            wait_solved(client, timeout)

    def log_tail(self, lines: int = 40) -> str:
        return self.server.tail(lines)

    def app_url(self, route: str = "") -> str:
        """The browser app's address that logs in with the admin token (``#token=…``), then
        goes to ``route`` (e.g. ``/missions/1/fleet``)."""
        suffix = f"&{route}" if route else ""
        return f"{self.base_url}/#token={self.token}{suffix}"


@dataclass
class PageWatch:
    """What a page did that a test must not let pass: console errors, uncaught exceptions,
    requests to hosts other than this machine (the app has no CDN and needs no internet)."""

    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    foreign_requests: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)

    def attach(self, page) -> None:
        page.on("console", self._console)
        page.on("pageerror", lambda error: self.page_errors.append(str(error)))
        page.on("request", self._request)
        page.on("requestfailed", self._failed)

    def _console(self, message) -> None:
        if message.type == "error":
            where = message.location or {}
            self.console_errors.append(f"{message.text} ({where.get('url', '?')})")

    def _request(self, request) -> None:
        parts = urlsplit(request.url)
        if parts.scheme in ("http", "https", "ws", "wss") and parts.hostname not in LOOPBACK:
            self.foreign_requests.append(request.url)

    def _failed(self, request) -> None:
        parts = urlsplit(request.url)
        if parts.hostname not in LOOPBACK:
            self.failed_requests.append(f"{request.url}: {request.failure}")

    def problems(self) -> list[str]:
        return (
            [f"console error: {m}" for m in self.console_errors]
            + [f"uncaught exception: {m}" for m in self.page_errors]
            + [f"request to a non-loopback host: {u}" for u in self.foreign_requests]
            + [f"failed request to a non-loopback host: {u}" for u in self.failed_requests]
        )


def open_app(page, ui_server: UiServer, route: str = "") -> None:
    """Open the browser app logged in with the admin token, at ``route`` if given."""
    page.goto(ui_server.app_url(route))


def open_step(page, ui_server: UiServer, mission_id: int, step: str) -> None:
    """Open the planner of a mission at ``step`` (e.g. ``"publish"``), its map drawn."""
    open_app(page, ui_server, f"/missions/{mission_id}/plan/{step}")
    page.get_by_role("tab", name=step.capitalize()).wait_for()
    page.locator(".leaflet-water-pane path").first.wait_for()
    page.wait_for_timeout(300)  # the map's first fit


def screenshot(page, artifacts_dir: Path, name: str, **options) -> Path:
    path = artifacts_dir / f"{name}.png"
    page.screenshot(path=str(path), **options)
    return path


def poll(condition, timeout: float, message: str, interval: float = 0.2):
    """Call ``condition`` until it returns something truthy; fails with ``message``."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(message)
        time.sleep(interval)


def water_points(page, rows: int = 40, cols: int = 60) -> list[tuple[float, float]]:
    """Screen points inside the mission's water fill (the SVG path in the water pane), found
    with the path's own hit test, on a grid over the map."""
    return page.evaluate(
        """([rows, cols]) => {
          const path = document.querySelector('.leaflet-water-pane path');
          const map = document.querySelector('.dn-map').getBoundingClientRect();
          const inv = path.getScreenCTM().inverse();
          const out = [];
          for (let r = 1; r < rows; r++) for (let c = 1; c < cols; c++) {
            const x = map.left + (c / cols) * map.width, y = map.top + (r / rows) * map.height;
            const p = new DOMPoint(x, y).matrixTransform(inv);
            if (path.isPointInFill(p)) out.push([x, y]);
          }
          return out;
        }""",
        [rows, cols],
    )


def upstream_row(page) -> tuple[float, list[tuple[float, float]]]:
    """The water points of the row a little below the top of the water (the upstream
    channel, above the fork): its y and its points from west to east."""
    points = water_points(page, rows=80, cols=160)
    ys = sorted({y for _, y in points})
    y = ys[len(ys) // 8]
    return y, sorted(p for p in points if p[1] == y)
