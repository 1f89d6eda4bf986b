"""Persistence: engine and sessions for SQLite (embedded) or PostgreSQL, and migrations."""

from __future__ import annotations

import fcntl
import hashlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event, make_url, text
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool

__all__ = ["POOL_CONNECTIONS", "exclusive", "make_engine", "make_sessionmaker", "upgrade"]

POOL_SIZE, POOL_OVERFLOW = 10, 30
POOL_CONNECTIONS = POOL_SIZE + POOL_OVERFLOW
"""Connections one process may open: the API's concurrent sessions plus the dispatcher's and
the event deriver's, with room to spare."""


def make_engine(url: str) -> Engine:
    """An engine with the settings each backend needs for a multi-process service.

    SQLite: write-ahead logging (readers do not block the writer), foreign keys on, and a
    busy timeout so the dispatcher and request threads wait for each other instead of failing.
    """
    if url.startswith("sqlite"):
        engine = create_engine(
            url,
            connect_args={"check_same_thread": False, "timeout": 30},
            hide_parameters=True,  # statement logs and errors never show token hashes
            pool_size=POOL_SIZE,
            max_overflow=POOL_OVERFLOW,
        )

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection, _record) -> None:
            cursor = dbapi_connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA busy_timeout=30000")
            cursor.close()

        return engine
    return create_engine(
        url, pool_pre_ping=True, pool_size=POOL_SIZE, max_overflow=POOL_OVERFLOW,
        hide_parameters=True,
    )  # fmt: skip


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def _lock_key(name: str) -> int:
    """A stable signed 64-bit advisory lock key for ``name``."""
    digest = hashlib.sha256(f"driftnav:{name}".encode()).digest()
    return int.from_bytes(digest[:8], "big", signed=True)


@contextmanager
def exclusive(url: str, name: str) -> Iterator[None]:
    """Hold the lock ``name`` across every process using the database at ``url``.

    For start-up work that several API processes starting together must do once (migrations,
    seeding the demo): PostgreSQL's session advisory lock on a connection of its own (released
    when it closes, so a process that dies never leaves it held); for SQLite an ``flock`` on a
    file beside the database (processes on one host are all SQLite can share). Not reentrant:
    a process must not take the same name twice at once.
    """
    parsed = make_url(url)
    if parsed.get_backend_name() == "postgresql":
        engine = create_engine(url, poolclass=NullPool)
        try:
            with engine.connect() as connection:
                key = {"key": _lock_key(name)}
                connection.execute(text("SELECT pg_advisory_lock(:key)"), key)
                connection.commit()
                try:
                    yield
                finally:
                    connection.execute(text("SELECT pg_advisory_unlock(:key)"), key)
                    connection.commit()
        finally:
            engine.dispose()
        return
    database = parsed.database
    if parsed.get_backend_name() != "sqlite" or not database or database == ":memory:":
        yield  # one process only
        return
    with open(f"{database}.{name}.lock", "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def upgrade(url: str, migrations_dir: Path, revision: str = "head") -> None:
    """Run the Alembic migrations on ``url`` up to ``revision``, one process at a time (the
    others, started at the same moment, wait and then find the schema at head)."""
    config = Config()
    config.set_main_option("script_location", str(migrations_dir))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    with exclusive(url, "migrate"):
        command.upgrade(config, revision)
