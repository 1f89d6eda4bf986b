"""Service fixtures: a fresh database per test on SQLite and on a real PostgreSQL server.

PostgreSQL comes from ``DRIFTNAV_TEST_POSTGRES_URL`` (``make test`` starts a server on
127.0.0.1 and sets it); each test gets its own database, created from that role and dropped
afterwards. Without the variable the PostgreSQL half fails and says how to get one.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from app.api.app import create_app
from app.db import make_engine, make_sessionmaker, upgrade
from app.service.tokens import create_token
from app.settings import Settings

POSTGRES_ENV = "DRIFTNAV_TEST_POSTGRES_URL"
DASK_ENV = "DRIFTNAV_TEST_DASK_SCHEDULER"


def postgres_server_url() -> str:
    url = os.environ.get(POSTGRES_ENV)
    if not url:
        pytest.fail(
            f"{POSTGRES_ENV} is not set: run `make test` (it starts PostgreSQL on 127.0.0.1), "
            "or point it at a PostgreSQL role that may CREATE DATABASE"
        )
    return url


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path) -> Iterator[str]:
    """A new, empty database: a SQLite file, or a PostgreSQL database made for this test."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'test.sqlite3'}"
        return
    server = make_url(postgres_server_url())
    name = f"driftnav_t_{uuid.uuid4().hex[:12]}"
    admin = create_engine(server, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield server.set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def make_settings(database_url: str, data_dir, **overrides) -> Settings:
    values = {
        "database_url": database_url,
        "data_dir": data_dir,
        "seed_demo": False,
        "job_poll_s": 0.05,
        "workers": 1,
        **overrides,
    }
    return Settings(**values)


@dataclass
class Service:
    """A running app (lifespan started) with one token per role."""

    client: TestClient
    settings: Settings
    tokens: dict[str, str]
    running: bool = True

    def stop(self) -> None:
        """Shut the app down as a server stop would (dispatcher and workers included)."""
        if self.running:
            self.running = False
            self.client.__exit__(None, None, None)

    def auth(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[role]}"}

    def as_(self, role: str) -> TestClient:
        """The client with ``role``'s token on every request."""
        self.client.headers["Authorization"] = f"Bearer {self.tokens[role]}"
        return self.client


def add_tokens(url: str, migrations_dir) -> dict[str, str]:
    upgrade(url, migrations_dir)
    engine = make_engine(url)
    with make_sessionmaker(engine).begin() as session:
        tokens = {
            role: create_token(session, role, role)[1] for role in ("viewer", "planner", "admin")
        }
    engine.dispose()
    return tokens


@pytest.fixture
def service_factory(database_url, tmp_path):
    """Start services on this test's database (several in turn, to test restarts)."""
    started = []

    def start(**overrides) -> Service:
        settings = make_settings(database_url, tmp_path / "data", **overrides)
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        tokens = add_tokens(settings.url, settings.migrations_dir)
        client = TestClient(create_app(settings))
        client.__enter__()
        started.append(Service(client, settings, tokens))
        return started[-1]

    yield start
    for service in reversed(started):
        service.stop()


@pytest.fixture
def service(service_factory) -> Service:
    return service_factory()
