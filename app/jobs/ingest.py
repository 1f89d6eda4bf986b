"""Group commit for telemetry: one writer thread stores, in one transaction, the fixes of every
request waiting at that moment.

Each commit is a flush to disk (SQLite's WAL, PostgreSQL's WAL), and SQLite has one writer at a
time: with a transaction per request, 1,000 GSM drifters reporting every 2 s queue behind the
flushes (measured: 156 of the 500 fixes/s offered on SQLite). Here requests hand their decoded
fixes to the writer and wait; while one group commits, the next one gathers, so an idle server
adds no delay and a busy one spreads a flush over many requests. A request is answered only
after the transaction holding its fixes committed, so nothing acknowledged can be lost. When a
group fails, its requests are written again one transaction each: a request that cannot be
stored fails alone, and each of the others is stored or refused on its own.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime

from sqlalchemy.orm import Session, sessionmaker

from app.core.fixes import Fix, Rejected
from app.services.tracks import IngestResult, store_fixes

__all__ = ["MAX_GROUP", "IngestWriter"]

log = logging.getLogger(__name__)

MAX_GROUP = 200
"""Requests per transaction at most (a few thousand fixes: one statement's worth)."""


@dataclass
class _Request:
    drifter_id: int
    items: Sequence[Fix | Rejected]
    protocol: str
    now: datetime
    done: threading.Event = field(default_factory=threading.Event)
    result: IngestResult | None = None
    error: BaseException | None = None

    def finish(self, result: IngestResult | None, error: BaseException | None = None) -> None:
        self.result, self.error = result, error
        self.done.set()


class IngestWriter:
    """Stores telemetry requests in group transactions on its own thread."""

    def __init__(self, sessions: sessionmaker[Session], *, max_group: int = MAX_GROUP) -> None:
        self.sessions = sessions
        self.max_group = max_group
        self._queue: queue.SimpleQueue[_Request | None] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="driftnav-ingest", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Finish the requests already handed over, then end the thread."""
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join(timeout=30)

    def store(
        self, drifter_id: int, items: Sequence[Fix | Rejected], *, protocol: str, now: datetime
    ) -> IngestResult:
        """Store one request's fixes; returns once they are committed, or raises the database
        error that kept them out (nothing of the request is stored then)."""
        if self._thread is None or not self._thread.is_alive():
            raise RuntimeError("the telemetry writer is not running")
        request = _Request(drifter_id, items, protocol, now)
        self._queue.put(request)
        request.done.wait()
        if request.error is not None:
            raise request.error
        assert request.result is not None
        return request.result

    def _loop(self) -> None:
        stopping = False
        while not stopping:
            first = self._queue.get()
            if first is None:
                break
            group = [first]
            while len(group) < self.max_group:
                try:
                    request = self._queue.get_nowait()
                except queue.Empty:
                    break
                if request is None:
                    stopping = True
                    break
                group.append(request)
            try:
                self._write(group)
            except BaseException as error:  # never leave a request waiting
                log.exception("the telemetry writer failed")
                for request in group:
                    if not request.done.is_set():
                        request.finish(None, error)

    def _write(self, group: list[_Request]) -> None:
        try:
            with self.sessions.begin() as session:
                results = [
                    store_fixes(session, r.drifter_id, r.items, protocol=r.protocol, now=r.now)
                    for r in group
                ]
        except Exception as error:
            if len(group) == 1:
                group[0].finish(None, error)
                return
            for request in group:
                self._write([request])
            return
        for request, result in zip(group, results, strict=True):
            request.finish(result)
