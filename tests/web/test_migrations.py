"""The Alembic migrations build exactly the schema the models describe, on both databases."""

import os
import subprocess
import sys
from pathlib import Path

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect

from app.db import upgrade
from app.db.models import Base
from app.settings import MIGRATIONS_DIR


def test_migrations_match_models(database_url):
    upgrade(database_url, MIGRATIONS_DIR)
    upgrade(database_url, MIGRATIONS_DIR)  # at head already: a no-op, not an error
    engine = create_engine(database_url)
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []
        assert context.get_current_revision() is not None
    tables = set(inspect(engine).get_table_names())
    engine.dispose()
    assert set(Base.metadata.tables) <= tables


def test_cli_db_upgrade(tmp_path):
    env = {**os.environ, "DRIFTNAV_DATA_DIR": str(tmp_path / "data")}
    env.pop("DRIFTNAV_DATABASE_URL", None)
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "db", "upgrade"],
        env=env, capture_output=True, text=True, check=True, cwd=Path(__file__).parents[2],
    )  # fmt: skip
    assert "database at head" in out.stdout
    database = tmp_path / "data" / "driftnav.sqlite3"
    engine = create_engine(f"sqlite:///{database}")
    assert "jobs" in inspect(engine).get_table_names()
    engine.dispose()
