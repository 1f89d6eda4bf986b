"""Background derivation of fleet events from stored fixes.

Ingest only stores fixes and marks the drifter; this thread recomputes the marked drifters'
events from their fixes (so the answer depends on the set of fixes, not on when they
arrived), at most once per ``interval_s`` per drifter, and re-checks every drifter for
staleness every ``max(stale_after_s / 10, interval_s)``. Each derivation resumes from the drifter's last replay
checkpoint (kept per process, by the inputs it was made under), so its cost follows the fixes
that arrived since, not the length of the track.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Drifter, Mission, PathChoice
from app.services.derivation import PolicyContext, derive_events, detail_json, policy_context
from app.services.policyfiles import LRU
from app.services.tracks import TRACK_CACHE_SIZE
from app.store import BlobStore

__all__ = ["EventDeriver"]

log = logging.getLogger(__name__)


class EventDeriver:
    def __init__(
        self,
        sessions: sessionmaker[Session],
        store: BlobStore,
        *,
        interval_s: float,
        stale_after_s: float,
        publish: Callable[[str, dict[str, Any]], None],
    ) -> None:
        self.sessions = sessions
        self.store = store
        self.interval_s = interval_s
        self.stale_after_s = stale_after_s
        self.publish = publish
        self._dirty: set[int] = set()
        self._lock = threading.Lock()  # guards _dirty
        self._running = threading.Lock()  # one run_once at a time
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_sweep = 0.0
        # (drifter id, created_at) -> (context digest, checkpoint); created_at tells a
        # drifter from a deleted one whose id SQLite reuses.
        self._checkpoints = LRU(TRACK_CACHE_SIZE)

    def mark(self, drifter_id: int) -> None:
        with self._lock:
            self._dirty.add(drifter_id)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="driftnav-events", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=30)

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.run_once()
            except Exception:  # keep deriving; logged with its traceback
                log.exception("event derivation failed")
            self._wake.wait(self.interval_s)

    def run_once(self, *, sweep: bool | None = None) -> None:
        """Derive the marked drifters' events (and all drifters' on a staleness sweep).

        One run at a time in this process (the thread's and a direct call, as in tests or an
        admin command, would otherwise insert the same events twice). A drifter whose
        derivation fails does not hold up the others: on a database error it is marked again
        for the next run, on any other error (logged) the next sweep retries it.
        """
        with self._running:
            now_clock = time.monotonic()
            if sweep is None:
                sweep = now_clock - self._last_sweep >= max(
                    self.stale_after_s / 10, self.interval_s
                )
            with self._lock:
                dirty, self._dirty = self._dirty, set()
            if sweep:
                try:
                    with self.sessions() as s:
                        dirty |= set(s.scalars(select(Drifter.id)))
                except DBAPIError:
                    self._remark(dirty)
                    raise
                self._last_sweep = now_clock
            failed: list[int] = []
            contexts: dict[tuple[int, int], PolicyContext] = {}  # per run: inputs may change
            for drifter_id in sorted(dirty):
                try:
                    self._derive(drifter_id, contexts)
                except DBAPIError:
                    self.mark(drifter_id)
                    failed.append(drifter_id)
                except Exception:
                    log.exception("deriving the events of drifter %s failed", drifter_id)
            if failed:
                log.warning("database error deriving drifters %s; retrying next run", failed)

    def _remark(self, drifter_ids: set[int]) -> None:
        with self._lock:
            self._dirty |= drifter_ids

    def _derive(self, drifter_id: int, contexts: dict[tuple[int, int], PolicyContext]) -> None:
        with self.sessions.begin() as s:
            drifter = s.get(Drifter, drifter_id)
            if drifter is None:
                return
            key = (drifter.mission_id, drifter.path_choice_id)
            if key not in contexts:
                mission, choice = s.get(Mission, key[0]), s.get(PathChoice, key[1])
                contexts[key] = policy_context(s, mission, choice, self.store)
            context = contexts[key]
            drifter_key = (drifter_id, drifter.created_at)
            digest, since = self._checkpoints.find(drifter_key) or (None, None)
            derived = derive_events(
                s, drifter, self.store, now=datetime.now(UTC), stale_after_s=self.stale_after_s,
                context=context, since=since if digest == context.digest else None,
            )  # fmt: skip
            name = drifter.name
        # Kept once committed: a rolled-back derivation's checkpoint would skip its events.
        self._checkpoints.put(drifter_key, (context.digest, derived.checkpoint))
        for event_id, event in derived.added:  # published once committed
            self.publish(
                "event",
                {"id": event_id, "drifter_id": drifter_id, "drifter": name, "kind": event.kind,
                 "t": event.t.isoformat(), "detail": detail_json(event.detail)},
            )  # fmt: skip
