"""Service fixtures: a fresh database per test on SQLite and on a real PostgreSQL server.

PostgreSQL comes from ``DRIFTNAV_TEST_POSTGRES_URL`` (``make test`` starts a server on
127.0.0.1 and sets it); each test gets its own database, created from that role and dropped
afterwards. Without the variable the PostgreSQL half fails and says how to get one.

The services' databases start migrated: each pytest process migrates one empty database of
each kind to head once (``migrated_templates``) and a test's database is a copy of it (a
PostgreSQL ``CREATE DATABASE … TEMPLATE``, a copied SQLite file), so the migrations run once
per process instead of once per test; the service still runs them at start and finds the
schema at head, as on any restart. ``database_url`` stays empty (the migration tests start
from nothing).
"""

from __future__ import annotations

import os
import shutil
import time
import uuid
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ProgrammingError

from app.db import upgrade
from app.settings import MIGRATIONS_DIR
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
def fresh_database(kind: str, directory, template: str | None = None) -> Iterator[str]:
    """A new database: a SQLite file in ``directory``, or a PostgreSQL database made for the
    caller and dropped afterwards; empty, or a copy of ``template`` (a SQLite file's path, a
    PostgreSQL database's name)."""
    if kind == "sqlite":
        path = directory / "test.sqlite3"
        if template is not None:
            shutil.copyfile(template, path)
        yield f"sqlite:///{path}"
        return
    server = make_url(postgres_server_url())
    name = f"driftnav_t_{uuid.uuid4().hex[:12]}"
    admin = create_engine(server, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(
            text(f'CREATE DATABASE "{name}"' + (f' TEMPLATE "{template}"' if template else ""))
        )
    try:
        yield server.set(database=name).render_as_string(hide_password=False)
    finally:
        drop_database(admin, name)
        admin.dispose()


class MigratedTemplates:
    """One empty database of each kind migrated to head, made on first use, for copies."""

    def __init__(self, directory) -> None:
        self.directory = directory
        self.made: dict[str, str] = {}
        self._databases: list[ExitStack] = []

    def __call__(self, kind: str) -> str:
        if kind not in self.made:
            stack = ExitStack()
            self._databases.append(stack)
            directory = self.directory / kind
            directory.mkdir()
            url = stack.enter_context(fresh_database(kind, directory))
            upgrade(url, MIGRATIONS_DIR)
            self.made[kind] = str(make_url(url).database)
        return self.made[kind]

    def close(self) -> None:
        for stack in reversed(self._databases):
            stack.close()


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


@pytest.fixture(scope="session")
def migrated_templates(tmp_path_factory) -> Iterator[MigratedTemplates]:
    templates = MigratedTemplates(tmp_path_factory.mktemp("templates"))
    try:
        yield templates
    finally:
        templates.close()


@pytest.fixture(params=["sqlite", "postgresql"])
def migrated_database_url(request, tmp_path, migrated_templates) -> Iterator[str]:
    """A new database for this test as ``database_url``, with the schema at head."""
    with fresh_database(request.param, tmp_path, migrated_templates(request.param)) as url:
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
def service_factory(migrated_database_url, tmp_path):
    """Start services on this test's database (several in turn, to test restarts)."""
    started = []

    def start(**overrides):
        started.append(start_service(migrated_database_url, tmp_path / "data", **overrides))
        return started[-1]

    yield start
    for service in reversed(started):
        service.stop()


@pytest.fixture
def service(service_factory):
    return service_factory()
