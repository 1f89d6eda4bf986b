"""Persistence: engine and sessions for SQLite (embedded) or PostgreSQL, and migrations."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

__all__ = ["POOL_CONNECTIONS", "make_engine", "make_sessionmaker", "upgrade"]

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
    return create_engine(url, pool_pre_ping=True, pool_size=POOL_SIZE, max_overflow=POOL_OVERFLOW)


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def upgrade(url: str, migrations_dir: Path, revision: str = "head") -> None:
    """Run the Alembic migrations on ``url`` up to ``revision``."""
    config = Config()
    config.set_main_option("script_location", str(migrations_dir))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    command.upgrade(config, revision)
