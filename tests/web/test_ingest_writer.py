"""The telemetry group-commit writer, on a real SQLite file and a real PostgreSQL database:
requests that queue while a transaction runs share the next one, and a request the database
refuses fails alone."""

from __future__ import annotations

import threading
import time
from datetime import UTC, datetime, timedelta

from sqlalchemy import event, func, select, text

from app.db import make_sessionmaker
from app.db.models import TelemetryFix
from app.jobs.ingest import IngestWriter
from tests.support.telemetry import fix_at, register, seconds_ago
from tests.support.webtools import create_channel_mission

REQUESTS = 10


def writer_counting_commits(engine) -> tuple[IngestWriter, list[int]]:
    """A writer with its own sessions, so the service's dispatcher's commits are not counted."""
    sessions = make_sessionmaker(engine)
    commits = [0]

    @event.listens_for(sessions, "after_commit")
    def _commit(_session) -> None:
        commits[0] += 1

    writer = IngestWriter(sessions)
    writer.start()
    return writer, commits


def stored(sessions, drifter_id: int) -> int:
    with sessions() as s:
        return s.scalar(select(func.count()).where(TelemetryFix.drifter_id == drifter_id))


def hold_write_lock(engine):
    """A connection that keeps telemetry inserts waiting until it is closed."""
    connection = engine.connect()
    if engine.dialect.name == "sqlite":
        connection.exec_driver_sql("BEGIN IMMEDIATE")
    else:
        connection.begin()
        connection.execute(text("LOCK TABLE fixes IN EXCLUSIVE MODE"))
    return connection


def wait_for_queue(writer, size: int) -> None:
    deadline = time.monotonic() + 30
    while writer._queue.qsize() != size and time.monotonic() < deadline:
        time.sleep(0.005)
    assert writer._queue.qsize() == size


def store_behind_a_lock(writer, engine, first, rest) -> list:
    """Store ``first`` while a lock holds its transaction, queue ``rest`` behind it, release:
    the writer then takes ``rest`` as one group. Returns each request's result or error."""
    requests = [first, *rest]
    results: list = [None] * len(requests)

    def run(index, drifter_id, fixes):
        try:
            results[index] = writer.store(drifter_id, fixes, protocol="json", now=datetime.now(UTC))
        except Exception as error:  # what the route turns into a 503
            results[index] = error

    lock = hold_write_lock(engine)
    threads = [threading.Thread(target=run, args=(i, *r)) for i, r in enumerate(requests)]
    threads[0].start()
    wait_for_queue(writer, 0)  # the writer took it and waits on the lock
    for thread in threads[1:]:
        thread.start()
    wait_for_queue(writer, len(rest))
    lock.close()
    for thread in threads:
        thread.join(timeout=60)
    writer.stop()
    return results


def test_requests_waiting_during_a_commit_share_the_next_one(service):
    mission = create_channel_mission(service.as_("planner"))
    drifter = register(service, mission["id"], "grouped")
    app = service.client.app.state.runtime
    engine = app.sessions.kw["bind"]
    writer, commits = writer_counting_commits(engine)
    start = seconds_ago(600)
    requests = [
        (drifter["id"], [fix_at(0.0, 700.0 - k, start + timedelta(seconds=k), seq=k)])
        for k in range(REQUESTS)
    ]
    results = store_behind_a_lock(writer, engine, requests[0], requests[1:])
    assert [r.counts()["accepted"] for r in results] == [1] * REQUESTS
    assert stored(app.sessions, drifter["id"]) == REQUESTS
    assert commits[0] == 2  # the first request's transaction, then one for the other nine


def test_a_request_the_database_refuses_fails_alone(service):
    mission = create_channel_mission(service.as_("planner"))
    drifters = [register(service, mission["id"], f"d{k}") for k in range(3)]
    app = service.client.app.state.runtime
    engine = app.sessions.kw["bind"]
    writer = IngestWriter(app.sessions)
    writer.start()
    t = seconds_ago(60)
    no_such_drifter = 10**9  # a foreign-key violation, on both databases
    requests = [(d["id"], [fix_at(0.0, 700.0, t, seq=1)]) for d in drifters]
    requests.insert(1, (no_such_drifter, [fix_at(0.0, 700.0, t, seq=1)]))
    results = store_behind_a_lock(writer, engine, requests[0], requests)
    refused = [r for r in results if isinstance(r, Exception)]
    assert len(refused) == 1 and "foreign key" in str(refused[0]).lower(), refused
    accepted = [r.counts() for r in results if not isinstance(r, Exception)]
    # the first drifter's fix was sent twice: alone (stored), then in the group (a duplicate)
    assert sorted((c["accepted"], c["duplicate"]) for c in accepted) == [(0, 1)] + [(1, 0)] * 3
    assert [stored(app.sessions, d["id"]) for d in drifters] == [1, 1, 1]
