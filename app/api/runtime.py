"""Everything one running app holds: built once in the lifespan, reached by requests only
through the typed dependencies of ``app.api.deps``."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from app.api.live import Broker, PgRelay
from app.api.ratelimit import RateLimits
from app.db import exclusive, make_engine, make_sessionmaker, upgrade
from app.jobs.deriver import EventDeriver
from app.jobs.dispatcher import Dispatcher
from app.jobs.executors import make_executor
from app.jobs.ingest import IngestWriter
from app.services.demo import seed_demo
from app.services.policyfiles import LRU
from app.services.tracks import TRACK_CACHE_SIZE
from app.settings import Settings
from app.store import BlobStore

__all__ = ["Runtime", "started"]

log = logging.getLogger("driftnav")


@dataclass
class Runtime:
    """The app's settings, database, store, workers, live feed and per-app caches.

    The decoded policy files and built core missions the planner caches
    (``app.services.policyfiles``, ``app.services.planner``) are keyed by content hashes, so
    they stay process-wide; the fleet's track summaries are keyed by drifter ids, which mean
    something only in one database, so they live here."""

    settings: Settings
    sessions: sessionmaker[Session]
    store: BlobStore
    dispatcher: Dispatcher
    broker: Broker
    deriver: EventDeriver
    ingest: IngestWriter
    limits: RateLimits
    """Rate limits (``app.api.ratelimit``); a test may swap them for ones on its own clock."""
    fleet_tracks: LRU
    """Each drifter's track summary for ``GET /fleet`` (``app.services.fleet_summary``)."""


@contextmanager
def started(settings: Settings) -> Iterator[Runtime]:
    """Migrate the database, seed the demo into an empty one, start the dispatcher (embedded
    workers, or Dask when a scheduler is configured), the event deriver and the ingest
    writer; stop them all on exit. Call from the event loop (the broker binds to it)."""
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.url, settings.migrations_dir)
    engine = make_engine(settings.url)
    sessions = make_sessionmaker(engine)
    store = BlobStore(settings.data_dir / "blobs")
    store.sweep_temporary()  # what a killed process left half-written
    if settings.seed_demo:  # once, however many processes start together
        with exclusive(settings.url, "seed-demo"), sessions.begin() as session:
            if seed_demo(
                session, max_cells=settings.max_cells,
                max_attempts=settings.job_max_attempts, store=store,
            ):  # fmt: skip
                log.info("seeded the demo mission and queued its solves")
    dispatcher = Dispatcher(
        sessions,
        make_executor(settings.dask_scheduler, settings.workers),
        store,
        lease_s=settings.job_lease_s,
        poll_s=settings.job_poll_s,
    )
    broker = Broker()
    broker.bind(asyncio.get_running_loop())
    relay = None
    if engine.dialect.name == "postgresql":  # several API processes may share it
        relay = PgRelay(settings.url, broker.deliver)
        relay.start()
        broker.relay_through(relay)
    deriver = EventDeriver(
        sessions, store, interval_s=settings.derive_interval_s,
        stale_after_s=settings.stale_after_s, publish=broker.publish,
    )  # fmt: skip
    runtime = Runtime(
        settings=settings,
        sessions=sessions,
        store=store,
        dispatcher=dispatcher,
        broker=broker,
        deriver=deriver,
        ingest=IngestWriter(sessions),
        limits=RateLimits(settings),
        fleet_tracks=LRU(TRACK_CACHE_SIZE),
    )
    dispatcher.start()
    deriver.start()
    runtime.ingest.start()
    try:
        yield runtime
    finally:
        runtime.ingest.stop()
        deriver.stop()
        dispatcher.stop()
        if relay is not None:
            relay.stop()
        engine.dispose()
