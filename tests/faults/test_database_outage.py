"""PostgreSQL lost under telemetry ingest (issue 7): devices get 503 with ``Retry-After``, the
drifters buffer and resend, and once the database is back the stored fixes are exactly the
fixes sent.

A private PostgreSQL server (``tests.support.pgserver.PgServer``; the shared cluster of
``.ci/services`` is never stopped) backs a real ``driftnav serve`` subprocess, which solves the
demo. The drifter emulator runs its fleet over REST while the test crashes PostgreSQL
(``pg_ctl stop -m immediate``, so connections die mid-transaction), probes the API during the
outage, and starts PostgreSQL again. The API process is never restarted: it must reconnect on its own.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from datetime import UTC, datetime, timedelta

import httpx
import pytest
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.pool import NullPool

from app.core.fixes import Fix
from app.db.models import Drifter, TelemetryFix
from app.emulator import EmulatorOptions
from app.telemetry import decode_lines, encode_line
from tests.support.pgserver import PgServer
from tests.support.serverproc import API, BackgroundFleet, Server

OUTAGE_S = 4.0
UNAVAILABLE = "the database is unavailable"


@pytest.fixture(scope="module")
def pg():
    server = PgServer()
    try:
        server.start()
        admin = create_engine(server.url, isolation_level="AUTOCOMMIT", poolclass=NullPool)
        with admin.connect() as c:
            c.execute(text("CREATE DATABASE driftnav"))
        yield server
    finally:
        server.close()


@pytest.fixture(scope="module")
def api(pg, tmp_path_factory):
    server = Server(
        tmp_path_factory.mktemp("pg-outage") / "data",
        env={"DRIFTNAV_DATABASE_URL": pg.database_url("driftnav")},
    )
    server.start()
    try:
        server.wait_for_demo()
        yield server
    finally:
        server.stop()


@pytest.fixture
def db(pg, api):
    """The test's own view of the database (no pool: every query connects afresh), and
    PostgreSQL running again after the test whatever it did."""
    engine = create_engine(pg.database_url("driftnav"), poolclass=NullPool)
    yield engine
    engine.dispose()
    if not pg.running():
        pg.start()


def _probe(api: Server, name: str) -> tuple[int, str]:
    """A drifter registered for the test's own posts: (id, device secret)."""
    mission_id = next(m["id"] for m in api.get("/missions") if m["name"] == "demo")
    r = httpx.post(
        f"{api.url}{API}/drifters", headers={"Authorization": f"Bearer {api.token}"},
        json={"name": name, "mission_id": mission_id, "path_choice": "main"}, timeout=30,
    )  # fmt: skip
    assert r.status_code == 201, r.text
    return r.json()["id"], r.json()["token"]


def _post_fix(api: Server, secret: str, fix: Fix, timeout: float = 30.0) -> httpx.Response:
    return httpx.post(
        f"{api.url}{API}/telemetry", content=(encode_line(fix) + "\n").encode(),
        headers={"Authorization": f"Bearer {secret}", "Content-Type": "text/plain"},
        timeout=timeout,
    )  # fmt: skip


def _fix(seq: int) -> Fix:
    t = datetime.now(UTC).replace(microsecond=0) - timedelta(seconds=5)
    return Fix(t=t, lat=38.2385, lon=-121.5195, mode="drift", seq=seq, battery_v=3.9)


def _unavailable(response: httpx.Response) -> None:
    assert response.status_code == 503, response.text
    assert response.headers.get("retry-after") == "5"
    assert UNAVAILABLE in response.json()["detail"]


def test_fixes_sent_through_a_database_outage_are_stored_exactly(api, pg, db):
    probe_id, probe = _probe(api, "probe-outage")
    options = EmulatorOptions(
        url=api.url, token=api.token, mission="demo", assignments={"main": 4, "side": 2},
        speedup=100.0, fix_interval=2.0, seed=7, duration=1200.0, prefix="pgout-",
        post_interval=0.5, keep_lines=True,
    )  # fmt: skip
    emulator = BackgroundFleet(options)
    emulator.start()
    stored_query = (
        select(func.count())
        .select_from(TelemetryFix)
        .join(Drifter, Drifter.id == TelemetryFix.drifter_id)
        .where(Drifter.name.like("pgout-%"))
    )
    deadline = time.monotonic() + 60
    with db.connect() as c:
        while c.scalar(stored_query) < 50:  # the fleet is reporting
            assert time.monotonic() < deadline and emulator.is_alive(), emulator.error
            time.sleep(0.2)

    pg.stop("immediate")  # a crash: posts in flight lose their connections mid-transaction
    down = time.monotonic()
    _unavailable(_post_fix(api, probe, _fix(0)))  # a dead server: the pool's connections
    _unavailable(_post_fix(api, probe, _fix(0)))  # and a refused reconnect
    r = httpx.get(f"{api.url}{API}/drifters/{probe_id}/manifest",
                  headers={"Authorization": f"Bearer {probe}"}, timeout=30)  # fmt: skip
    _unavailable(r)  # every route, not only ingest: 503, not 500
    _unavailable(httpx.get(f"{api.url}{API}/health", timeout=30))
    time.sleep(max(0.0, OUTAGE_S - (time.monotonic() - down)))
    assert emulator.is_alive(), "the fleet finished before the outage ended"
    pg.start()  # recovers from its WAL; the API process was not touched

    # Recovered by itself: the very first request after the restart is stored.
    r = _post_fix(api, probe, _fix(0))
    assert r.status_code == 200 and r.text == "OK 1 0 0\n", r.text
    report = emulator.report()

    assert report.complete
    assert sum(d.unavailable for d in report.drifters) > 0, "no post was answered 503"
    assert sum(d.rejected for d in report.drifters) == 0, report.rejections
    sent = {}
    for drifter in report.drifters:
        assert len(drifter.delivered) == drifter.recorded == drifter.acknowledged
        body = ("\n".join(drifter.delivered) + "\n").encode()
        for fix in decode_lines(body, now=datetime.now(UTC)):
            assert isinstance(fix, Fix), fix
            key = (drifter.name, fix.t, fix.seq)
            assert key not in sent, f"the emulator took fix {key} twice"
            sent[key] = (fix.lat, fix.lon, fix.mode, fix.policy_sha, fix.battery_v, fix.hdop,
                         fix.sats)  # fmt: skip
    columns = (Drifter.name, TelemetryFix.t, TelemetryFix.seq_key, TelemetryFix.lat,
               TelemetryFix.lon, TelemetryFix.mode, TelemetryFix.policy_sha,
               TelemetryFix.battery_v, TelemetryFix.hdop, TelemetryFix.sats)  # fmt: skip
    query = select(*columns).join(Drifter, Drifter.id == TelemetryFix.drifter_id)
    with db.connect() as c:
        rows = c.execute(query.where(Drifter.name.like("pgout-%"))).all()
    keys = Counter((name, t.astimezone(UTC), seq) for name, t, seq, *_ in rows)
    assert [k for k, n in keys.items() if n > 1] == []  # no duplicates
    stored = {(name, t.astimezone(UTC), seq): tuple(values) for name, t, seq, *values in rows}
    assert sorted(set(sent) - set(stored)) == []  # no loss
    assert sorted(set(stored) - set(sent)) == []  # nothing that was not sent
    assert stored == sent  # and every field as sent


def test_a_connection_dropped_mid_transaction_is_a_503_and_the_resend_is_stored(api, pg, db):
    _, probe = _probe(api, "probe-reset")
    fix = _fix(1)
    holder = db.connect()
    reply: dict = {}
    try:
        holder.execute(text("LOCK TABLE fixes IN SHARE MODE"))  # inserts wait, reads do not
        post = threading.Thread(target=lambda: reply.update(r=_post_fix(api, probe, fix)))
        post.start()
        waiting = text(
            "SELECT pid FROM pg_stat_activity WHERE wait_event_type = 'Lock' "
            "AND query LIKE 'INSERT INTO fixes%'"
        )
        deadline = time.monotonic() + 30
        with db.connect() as watcher:  # not the holder's: activity is a snapshot per transaction
            while not (pids := watcher.scalars(waiting).all()):
                assert time.monotonic() < deadline, "the ingest never reached its INSERT"
                watcher.rollback()
                time.sleep(0.05)
            assert len(pids) == 1, pids
            # The writer's backend ends inside its open transaction, as a server crash or a
            # network cut would end it.
            watcher.execute(text("SELECT pg_terminate_backend(:pid)"), {"pid": pids[0]})
        post.join(timeout=30)
        assert not post.is_alive()
    finally:
        holder.rollback()
        holder.close()
    _unavailable(reply["r"])
    # Nothing of it was stored: the resend is accepted, not a duplicate; then a duplicate.
    assert _post_fix(api, probe, fix).text == "OK 1 0 0\n"
    assert _post_fix(api, probe, fix).text == "OK 0 1 0\n"
