"""The Alembic migrations build exactly the schema the models describe, on both databases."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect, text

from app.db import upgrade
from app.db.models import Base, Publication, utcnow
from app.settings import MIGRATIONS_DIR
from tests.support.telemetry import as_json, post_json, register, seconds_ago, track
from tests.support.webtools import create_channel_mission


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


def test_the_fix_count_is_backfilled_from_the_stored_fixes(service):
    """0004 adds ``drifters.fixes_stored``: on a database that had fixes before it, each
    drifter's count is that of its fixes."""
    mission = create_channel_mission(service.as_("planner"))
    drifters = [register(service, mission["id"], name) for name in ("a", "b")]
    fixes = track([0.0] * 5, "ddaad", seconds_ago(120))
    assert post_json(service, drifters[0]["token"], [as_json(f) for f in fixes]).status_code == 200
    service.stop()
    url = service.settings.url
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    command.downgrade(config, "0003")
    upgrade(url, MIGRATIONS_DIR)
    engine = create_engine(url)
    with engine.connect() as connection:
        counts = dict(connection.execute(text("SELECT name, fixes_stored FROM drifters")).all())
    engine.dispose()
    assert counts == {"a": 5, "b": 0}


def test_publication_overrides_migrate_down_and_up(service):
    """0005 adds ``publications.override_reason`` and ``override_problems``: a downgrade drops
    them and keeps the publications; upgrading again gives the earlier ones no override."""
    mission = create_channel_mission(service.as_("planner"))
    with service.client.app.state.runtime.sessions.begin() as session:
        problems = [
            {"kind": "uncovered", "message": "the cycle is not covered from 06:00 to 08:00 UTC"}
        ]
        session.add_all([
            Publication(mission_id=mission["id"], created_at=utcnow(), created_by="planner"),
            Publication(mission_id=mission["id"], created_at=utcnow(), created_by="planner",
                        override_reason="night runs", override_problems=problems),
        ])  # fmt: skip
    service.stop()
    url = service.settings.url
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    command.downgrade(config, "0004")
    engine = create_engine(url)
    columns = {c["name"] for c in inspect(engine).get_columns("publications")}
    assert columns == {"id", "mission_id", "created_at", "created_by"}
    with engine.connect() as connection:
        assert connection.execute(text("SELECT count(*) FROM publications")).scalar() == 2
    engine.dispose()
    upgrade(url, MIGRATIONS_DIR)
    engine = create_engine(url)
    with engine.connect() as connection:
        rows = connection.execute(
            text("SELECT override_reason, override_problems FROM publications ORDER BY id")
        ).all()
    engine.dispose()
    assert [tuple(row) for row in rows] == [(None, None), (None, None)]


def test_window_phases_turn_from_cycles_to_degrees_and_missions_gain_an_epoch(service):
    """0007: a synthetic window's ``phase`` is in degrees (it was in cycles: ×360 up, ÷360
    down), and ``missions.tidal_epoch`` is added with the UNIX epoch for earlier missions."""
    client = service.as_("planner")
    mission = create_channel_mission(client)
    r = client.patch(
        f"/api/v1/missions/{mission['id']}", json={"tidal_epoch": "2026-12-01T06:00+01:00"}
    )
    assert r.status_code == 200, r.text
    assert r.json()["tidal_epoch"] == "2026-12-01T05:00:00Z"
    window = client.get(f"/api/v1/missions/{mission['id']}/windows").json()[0]
    window["flow"]["phase"] = 72.0
    body = {k: window[k] for k in ("name", "validity", "flow")}
    r = client.put(f"/api/v1/missions/{mission['id']}/windows/{window['name']}", json=body)
    assert r.status_code == 200, r.text
    service.stop()
    url = service.settings.url
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))

    def stored() -> tuple[float, set[str]]:
        engine = create_engine(url)
        with engine.connect() as connection:
            (flow,) = connection.execute(text("SELECT flow FROM tidal_windows")).one()
        columns = {c["name"] for c in inspect(engine).get_columns("missions")}
        engine.dispose()
        flow = json.loads(flow) if isinstance(flow, str) else flow
        return flow["phase"], columns

    command.downgrade(config, "0006")
    phase, columns = stored()
    assert phase == pytest.approx(0.2) and "tidal_epoch" not in columns
    upgrade(url, MIGRATIONS_DIR)
    phase, columns = stored()
    assert phase == pytest.approx(72.0) and "tidal_epoch" in columns
    engine = create_engine(url)
    with engine.connect() as connection:
        epoch = connection.execute(text("SELECT tidal_epoch FROM missions")).scalar()
    engine.dispose()
    assert epoch == "1970-01-01T00:00:00Z"  # dropped by the downgrade: the default comes back
