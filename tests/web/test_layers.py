"""The layers around the core point down only: db, jobs and services know nothing of the web."""

from pathlib import Path

import pytest

from tests.support.imports import imported_modules

APP = Path(__file__).resolve().parents[2] / "app"
WEB = ("fastapi", "starlette", "uvicorn", "app.api")
LOWER = sorted(p for layer in ("db", "jobs", "services") for p in (APP / layer).rglob("*.py"))


@pytest.mark.parametrize("path", LOWER, ids=lambda p: str(p.relative_to(APP)))
def test_lower_layers_import_no_web_code(path):
    web = [m for m in imported_modules(path) if m.split(".")[0] in WEB or m.startswith(WEB)]
    assert web == []


def test_sessions_cannot_starve_the_pool():
    """Concurrent request sessions stay below the connections a process may open, leaving
    the dispatcher and the event deriver theirs (the download benchmark deadlocked before)."""
    from app.api.deps import SESSION_CONCURRENCY
    from app.db import POOL_CONNECTIONS

    assert SESSION_CONCURRENCY + 2 < POOL_CONNECTIONS
