"""Service fixtures: a fresh database per test on SQLite and on a real PostgreSQL server.

PostgreSQL comes from ``DRIFTNAV_TEST_POSTGRES_URL`` (``make test`` starts a server on
127.0.0.1 and sets it); each test gets its own database, created from that role and dropped
afterwards. Without the variable the PostgreSQL half fails and says how to get one.
"""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ProgrammingError

from tests.support.webtools import POSTGRES_ENV, start_service, wait_for_jobs


def postgres_server_url() -> str:
    url = os.environ.get(POSTGRES_ENV)
    if not url:
        pytest.fail(
            f"{POSTGRES_ENV} is not set: run `make test` (it starts PostgreSQL on 127.0.0.1), "
            "or point it at a PostgreSQL role that may CREATE DATABASE"
        )
    return url


@contextmanager
def fresh_database(kind: str, directory) -> Iterator[str]:
    """A new, empty database: a SQLite file in ``directory``, or a PostgreSQL database made
    for the caller and dropped afterwards."""
    if kind == "sqlite":
        yield f"sqlite:///{directory / 'test.sqlite3'}"
        return
    server = make_url(postgres_server_url())
    name = f"driftnav_t_{uuid.uuid4().hex[:12]}"
    admin = create_engine(server, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield server.set(database=name).render_as_string(hide_password=False)
    finally:
        drop_database(admin, name)
        admin.dispose()


def drop_database(admin, name: str, attempts: int = 20) -> None:
    """DROP … WITH (FORCE), retried: it may not end a backend of another role (an autovacuum
    worker on the test database), which is gone a moment later."""
    for attempt in range(attempts):
        try:
            with admin.connect() as c:
                c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
            return
        except ProgrammingError:
            if attempt == attempts - 1:
                raise
            time.sleep(0.5)


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request, tmp_path) -> Iterator[str]:
    """A new, empty database: a SQLite file, or a PostgreSQL database made for this test."""
    with fresh_database(request.param, tmp_path) as url:
        yield url


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def solved_demo(request, tmp_path_factory):
    """One service per module and database with the demo seeded and all 8 solves finished,
    for tests that only read it (or restore what they change)."""
    directory = tmp_path_factory.mktemp(f"demo-{request.param}")
    with fresh_database(request.param, directory) as url:
        service = start_service(url, directory / "data", seed_demo=True)
        try:
            client = service.as_("viewer")
            jobs = client.get("/api/v1/jobs").json()
            done = wait_for_jobs(client, [j["id"] for j in jobs], timeout=240)
            assert {j["status"] for j in done} == {"successful"}, done
            yield service
        finally:
            service.stop()


@pytest.fixture
def service_factory(database_url, tmp_path):
    """Start services on this test's database (several in turn, to test restarts)."""
    started = []

    def start(**overrides):
        started.append(start_service(database_url, tmp_path / "data", **overrides))
        return started[-1]

    yield start
    for service in reversed(started):
        service.stop()


@pytest.fixture
def service(service_factory):
    return service_factory()
