"""The scale-out deployment of docs/deployment.md, on one machine.

Three real ``driftnav serve`` processes start at the same moment on one new PostgreSQL
database (the cluster of ``.ci/services``) and one data directory, solving on the Dask
scheduler of ``.ci/services``, behind Debian's nginx running the committed
``deploy/nginx/default.conf.template`` (the file docker-compose.yml mounts) with loopback
upstreams, round-robin. Through the proxy: the demo is seeded and its eight solves queued once
and run once each on Dask; an emulated fleet of 30 drifters reports; a dashboard's SSE
connection, held by one API process, sees every fix the fleet got acknowledged, whichever
process took it, and every fleet event once; the database holds exactly the acknowledged fixes.

A second test races four dispatchers (each with its own engine, as separate processes would
have) for the same queued jobs on PostgreSQL: each job is claimed once.
"""

from __future__ import annotations

import json
import os
import queue
import sys
import threading
import time
import uuid
from concurrent.futures import Future
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
import pytest
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import make_url

from app.db import make_engine, make_sessionmaker, upgrade
from app.db.models import FleetEvent, Job, Mission, Policy, TelemetryFix
from app.emulator import EmulatorOptions, emulate
from app.jobs.dispatcher import Dispatcher
from app.settings import Settings
from app.store import BlobStore
from tests.support.webtools import DASK_ENV, POSTGRES_ENV

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
from _cluster import Cluster  # noqa: E402

API = "/api/v1"
PROCESSES = 3
STREAMED_PER_REQUEST = 50  # app/api/routes/telemetry.py: accepted[-50:]


def _env(name: str) -> str:
    value = os.environ.get(name)
    if not value:
        pytest.fail(f'{name} is not set: run `.ci/services up && eval "$(.ci/services env)"`')
    return value


class Subscriber:
    """A dashboard's live connection through the proxy: a thread parses the SSE messages."""

    def __init__(self, base: str, token: str) -> None:
        self.messages: queue.Queue = queue.Queue()
        self.connected = threading.Event()
        self._client = httpx.Client(base_url=base, timeout=httpx.Timeout(10, read=60))
        self._stop = False
        self._thread = threading.Thread(target=self._read, args=(token,), daemon=True)
        self._thread.start()
        assert self.connected.wait(30), "the stream did not open"

    def _read(self, token: str) -> None:
        headers = {"Authorization": f"Bearer {token}"}
        try:
            with self._client.stream("GET", f"{API}/stream", headers=headers) as response:
                assert response.status_code == 200, response.status_code
                fields: dict[str, str] = {}
                for line in response.iter_lines():
                    if line.startswith(":"):
                        self.connected.set()
                    elif line == "" and fields:
                        self.messages.put((fields.get("event"), json.loads(fields["data"])))
                        fields = {}
                    elif line:
                        name, _, value = line.partition(":")
                        fields[name] = value.removeprefix(" ")
                    if self._stop:
                        return
        except Exception as error:  # the test closes the client under the reader
            if not self._stop:
                self.messages.put(("error", repr(error)))

    def drain(self) -> list[tuple[str, dict]]:
        out = []
        while True:
            try:
                out.append(self.messages.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        self._stop = True
        self._client.close()
        self._thread.join(timeout=1)  # else it ends when nginx closes the connection


def _wait_for_jobs(client: httpx.Client, timeout: float) -> list[dict]:
    deadline = time.monotonic() + timeout
    while True:
        jobs = client.get(f"{API}/jobs").raise_for_status().json()
        assert not [j for j in jobs if j["status"] in ("failed", "dismissed")], jobs
        if jobs and all(j["status"] == "successful" for j in jobs):
            return jobs
        assert time.monotonic() < deadline, [(j["id"], j["status"], j["progress"]) for j in jobs]
        time.sleep(0.3)


def _uncapped_gaps(stored, seen: set) -> list:
    """Stored fixes the stream should have carried but did not. The stream carries the 50
    newest accepted fixes of each telemetry request (a drifter's backlog resent after an
    outage is history, not news), so a missing run of a drifter's fixes must be followed
    by at least 50 fixes that were streamed: the rest of that request."""
    tracks: dict[int, list[str]] = {}
    for drifter_id, t in sorted(stored):
        tracks.setdefault(drifter_id, []).append(t.astimezone(UTC).isoformat())
    wrong = []
    for drifter_id, times in tracks.items():
        streamed = [(drifter_id, t) in seen for t in times]
        i = 0
        while i < len(times):
            if streamed[i]:
                i += 1
                continue
            j = i
            while j < len(times) and not streamed[j]:
                j += 1
            if j + STREAMED_PER_REQUEST > len(times) or not all(
                streamed[j : j + STREAMED_PER_REQUEST]
            ):
                wrong += [(drifter_id, t) for t in times[i:j]]
            i = j
    return wrong


def _dask_workers(address: str) -> set[str]:
    """``host:pid`` of every Dask worker process, as a solve reports where it ran."""
    from distributed import Client

    with Client(address, timeout=30, set_as_default=False) as client:
        info = client.run(lambda: (__import__("socket").gethostname(), os.getpid()))
    return {f"{host}:{pid}" for host, pid in info.values()}


def test_three_api_processes_behind_nginx_share_one_fleet(tmp_path):
    scheduler = _env(DASK_ENV)
    started = time.monotonic()
    with Cluster(
        processes=PROCESSES, server_url=_env(POSTGRES_ENV), dask_scheduler=scheduler, proxy=True,
        env={"DRIFTNAV_JOB_POLL_S": "0.2"},
    ) as cluster:  # fmt: skip
        cluster.wait_ready(timeout=90)
        ready_s = time.monotonic() - started
        engine = create_engine(cluster.database_url)
        try:
            # Started together: the migrations ran once (each waited for the lock, then found
            # the schema at head) and the demo was seeded once, its eight solves queued once.
            with engine.connect() as c:
                assert c.scalar(text("SELECT count(*) FROM alembic_version")) == 1
                assert c.scalar(select(func.count()).select_from(Mission)) == 1
                assert c.scalar(select(func.count()).select_from(Job)) == 8

            planner, viewer = cluster.token("planner"), cluster.token("viewer")
            operator = httpx.Client(
                base_url=cluster.base, headers={"Authorization": f"Bearer {viewer}"}, timeout=30
            )
            # Up to 600 s: on a fresh clone the Dask worker compiles the kernels first.
            jobs = _wait_for_jobs(operator, timeout=600)
            solved_s = time.monotonic() - started
            # Each solve was claimed once and made one policy, on Dask: a job names the Dask
            # worker (host:pid) once the worker's 'started' event is applied, else the API
            # process that claimed it (host:pid:tag; a short solve may finish first).
            workers = _dask_workers(scheduler)
            assert [j["attempts"] for j in jobs] == [1] * 8, jobs
            pids = {str(p) for p in cluster.pids()}
            named = [j["worker"] for j in jobs]
            assert all(w in workers or w.split(":")[1] in pids for w in named), (named, workers)
            assert set(named) & workers, (named, workers)
            with engine.connect() as c:
                policies = c.execute(select(Policy.id, Policy.inputs_hash)).all()
            assert len(policies) == 8 == len({h for _, h in policies})
            assert sorted(j["policy_id"] for j in jobs) == sorted(p for p, _ in policies)

            subscriber = Subscriber(cluster.base, viewer)
            try:
                # The fleet's clock ends at the wall clock: fixes from the last 10 emulated
                # minutes, played at 60× (about 10 s of wall time).
                options = EmulatorOptions(
                    url=cluster.base, token=planner, mission="demo",
                    assignments={"main": 20, "side": 10}, speedup=60.0, fix_interval=2.0,
                    seed=3, duration=600.0, prefix=f"so{uuid.uuid4().hex[:4]}-",
                    sync_interval=1200.0,
                )  # fmt: skip
                report = emulate(options, log=lambda _: None)
                fleet_s = time.monotonic() - started
                # Let the derivers see the last fixes and the stream deliver them.
                time.sleep(2 * Settings().derive_interval_s + 1)
                with engine.connect() as c:
                    event_rows = c.execute(select(FleetEvent.id, FleetEvent.drifter_id)).all()
                time.sleep(2)
                messages = subscriber.drain()
            finally:
                subscriber.close()

            summary = report.summary()
            fixes = summary["fixes"]
            assert report.complete and fixes["rejected"] == fixes["unsent"] == 0, summary
            assert fixes["acknowledged"] == fixes["recorded"] > 30 * 100, fixes
            ids = {d.id for d in report.drifters}
            with engine.connect() as c:
                stored = c.execute(
                    select(TelemetryFix.drifter_id, TelemetryFix.t).where(
                        TelemetryFix.drifter_id.in_(ids)
                    )
                ).all()
            # Zero loss, no doubles: the database holds exactly the acknowledged fixes.
            assert len(stored) == len(set(stored)) == fixes["acknowledged"]
            for drifter in report.drifters:
                assert sum(d == drifter.id for d, _ in stored) == drifter.acknowledged

            # Round-robin: every API process took a share of the telemetry.
            posts = cluster.upstream_counts(f"{API}/telemetry")
            assert set(posts) == set(cluster.upstreams), posts
            assert min(posts.values()) >= summary["posts"] / PROCESSES / 2, posts

            # The one dashboard connection saw every stored fix, ingested by any process,
            # once; and every event, each once.
            assert not [m for m in messages if m[0] == "error"], messages[-3:]
            seen = [(d["drifter_id"], d["t"]) for kind, d in messages if kind == "fix"]
            assert len(seen) == len(set(seen))
            expected = {(d, t.astimezone(UTC).isoformat()) for d, t in stored}
            assert set(seen) <= expected, "a fix was streamed that is not stored"
            capped = _uncapped_gaps(stored, set(seen))
            assert not capped, f"fixes missing from the stream: {capped[:5]}"
            published = [d["id"] for kind, d in messages if kind == "event"]
            assert len(published) == len(set(published)), "an event was published twice"
            mine = {i for i, d in event_rows if d in ids}
            assert mine, "no event was derived (every drifter turns stale at least)"
            assert mine <= set(published), sorted(mine - set(published))[:10]
            # Last, as it spends the proxy address's failed-authentication allowance: a client
            # cannot name its own address through nginx (each process keeps its own bucket).
            guesser = {"Authorization": "Bearer dn_guess", "X-Forwarded-For": "198.51.100.7"}
            for _ in range(2 * PROCESSES * (Settings().rate_auth_failures_burst + 1)):
                refused = operator.get(f"{API}/missions", headers=guesser)
                if refused.status_code == 429:
                    break
            assert refused.status_code == 429, refused.text
            assert "client address 127.0.0.1 " in refused.json()["detail"], refused.text
            assert not cluster.errors(), cluster.errors()
            cluster.check_running()
            print(
                f"fixes {fixes['acknowledged']}, posts per API process {dict(posts)}, "
                f"events {len(mine)}; ready {ready_s:.0f} s, solved {solved_s:.0f} s, fleet done "
                f"{fleet_s:.0f} s, checked {time.monotonic() - started:.0f} s"
            )
        finally:
            engine.dispose()


class PendingExecutor:
    """Accepts solves and never finishes them: records which dispatcher was handed which job
    (the claim is what is under test; the futures stay pending so nothing is re-queued)."""

    name = "pending"

    def __init__(self, record: list, owner: int, slots: int) -> None:
        self.record, self.owner, self.slots = record, owner, slots

    def capacity(self) -> int:
        return self.slots

    def submit(self, job_id, attempt, spec, flow_files) -> Future:
        self.record.append((job_id, attempt, self.owner))
        return Future()

    def events(self) -> list:
        return []

    def close(self) -> None:
        pass


def test_dispatchers_in_several_processes_claim_each_job_once(tmp_path):
    server = make_url(_env(POSTGRES_ENV))
    name = f"driftnav_t_{uuid.uuid4().hex[:12]}"
    admin = create_engine(server, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    url = server.set(database=name).render_as_string(hide_password=False)
    engines = []
    try:
        upgrade(url, Settings().migrations_dir)
        setup = make_engine(url)
        engines.append(setup)
        with make_sessionmaker(setup).begin() as s:
            from app.services.demo import seed_demo

            assert seed_demo(s, max_cells=4_000_000, max_attempts=3, store=BlobStore(tmp_path))
            # Twenty more queued jobs like the demo's eight.
            template = s.scalars(select(Job)).first()
            for i in range(20):
                s.add(Job(**{
                    c.key: getattr(template, c.key) for c in Job.__table__.columns
                    if c.key not in ("id", "inputs_hash")
                }, inputs_hash=f"{i:064x}"))  # fmt: skip
        with setup.connect() as c:
            queued = set(c.scalars(select(Job.id).where(Job.status == "accepted")))
        assert len(queued) == 28

        record: list = []
        dispatchers = []
        # Seven slots each: no three dispatchers can hold the 28 jobs, so claiming them all
        # takes all four at once, however the threads are scheduled (with a slot per job each, a
        # loaded CI machine once let the first thread claim every job before the others ran).
        for owner in range(4):
            engine = make_engine(url)
            engines.append(engine)
            dispatcher = Dispatcher(
                make_sessionmaker(engine), PendingExecutor(record, owner, slots=7),
                BlobStore(tmp_path), lease_s=60, poll_s=0.01,
            )  # fmt: skip
            dispatchers.append(dispatcher)
        barrier = threading.Barrier(len(dispatchers))

        def claim(dispatcher: Dispatcher) -> None:
            barrier.wait()
            for _ in range(40):  # a claim that loses every race to the others takes nothing
                dispatcher._claim()

        threads = [threading.Thread(target=claim, args=(d,)) for d in dispatchers]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)

        claimed = [job_id for job_id, _, _ in record]
        assert sorted(claimed) == sorted(queued), "each job handed to exactly one dispatcher"
        assert len({owner for _, _, owner in record}) > 1, "no race happened"
        with setup.connect() as c:
            rows = c.execute(select(Job.id, Job.status, Job.attempts, Job.worker)).all()
        owners = {job_id: owner for job_id, _, owner in record}
        for job_id, status, attempts, worker in rows:
            assert (status, attempts) == ("running", 1)
            assert worker == dispatchers[owners[job_id]].name
        lease_deadline = datetime.now(UTC) + timedelta(seconds=30)
        with setup.connect() as c:
            assert c.scalar(
                select(func.count()).select_from(Job).where(Job.lease_expires_at < lease_deadline)
            ) == 0  # fmt: skip
    finally:
        for engine in engines:
            engine.dispose()
        for attempt in range(20):
            try:
                with admin.connect() as c:
                    c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
                break
            except Exception:
                if attempt == 19:
                    raise
                time.sleep(0.5)
        admin.dispose()
