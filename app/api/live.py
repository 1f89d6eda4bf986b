"""Live fan-out of fixes and events to server-sent-event subscribers.

Publishers run in worker threads (request handlers, the event deriver); subscribers are
asyncio queues on the server's event loop. A subscriber that falls behind loses its oldest
messages, never blocks a publisher.

One process (SQLite, ``make run``): :class:`Broker` hands each message straight to this
process's subscribers. Several API processes on one PostgreSQL database: each process's
:class:`PgRelay` sends what it publishes as ``NOTIFY`` on the channel :data:`CHANNEL` and
``LISTEN``\\ s on it, and every message (its own too) reaches every process's subscribers in
the order the notifying transactions committed. A dashboard connected to any API process so
sees the fixes ingested and the events derived by all of them.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import queue
import threading
from collections.abc import AsyncIterator, Callable
from typing import Any

__all__ = ["CHANNEL", "Broker", "PgRelay"]

log = logging.getLogger(__name__)

QUEUE_SIZE = 1000
HEARTBEAT_S = 15.0
CHANNEL = "driftnav_live"
PAYLOAD_BYTES = 7900
"""Largest NOTIFY payload sent (PostgreSQL refuses 8000 bytes and more)."""
RELAY_BACKLOG = 20_000
"""Messages waiting to be sent at most; beyond it the oldest are dropped, as for a subscriber."""
LISTEN_POLL_S = 0.1
"""How often the relay's listener looks up from its connection to see whether it should stop:
a server (or a test's service) stops within about this long."""


class Broker:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subscribers: set[asyncio.Queue] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._relay: PgRelay | None = None

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def relay_through(self, relay: PgRelay) -> None:
        """Publish through ``relay`` (every process's subscribers) instead of locally."""
        self._relay = relay

    def publish(self, kind: str, data: dict[str, Any]) -> None:
        """Send ``data`` as an SSE message of type ``kind`` to every subscriber (any thread)."""
        message = f"event: {kind}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"
        if self._relay is not None:
            self._relay.send(message)
        else:
            self.deliver([message])

    def deliver(self, messages: list[str]) -> None:
        """Hand SSE messages to this process's subscribers (any thread)."""
        if self._loop is None or not messages:
            return
        with self._lock:
            queues = list(self._subscribers)
        for q in queues:
            self._loop.call_soon_threadsafe(_offer, q, messages)

    async def stream(self) -> AsyncIterator[str]:
        """Messages for one subscriber, with a comment line as heartbeat when idle; what has
        queued up meanwhile goes out in one chunk."""
        q: asyncio.Queue = asyncio.Queue(QUEUE_SIZE)
        with self._lock:
            self._subscribers.add(q)
        try:
            yield ": connected\n\n"
            while True:
                try:
                    first = await asyncio.wait_for(q.get(), HEARTBEAT_S)
                except TimeoutError:
                    yield ": heartbeat\n\n"
                    continue
                chunk = [first]
                while not q.empty():
                    chunk.append(q.get_nowait())
                yield "".join(chunk)
        finally:
            with self._lock:
                self._subscribers.discard(q)

    @property
    def subscribers(self) -> int:
        return len(self._subscribers)


def _offer(q: asyncio.Queue, messages: list[str]) -> None:
    for message in messages:
        if q.full():
            q.get_nowait()  # drop the oldest rather than stall
        q.put_nowait(message)


def _libpq_url(url: str) -> str:
    """A SQLAlchemy ``postgresql+psycopg://`` URL as psycopg's own connection string."""
    from sqlalchemy import make_url

    return make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)


class PgRelay:
    """NOTIFY what this process publishes, LISTEN for what every process published.

    A sender thread takes the messages queued by :meth:`send` and notifies them in one
    transaction per batch, as few payloads of at most :data:`PAYLOAD_BYTES` as fit (a busy
    ingest does not cost a notification per fix). A listener thread on a connection of its own
    hands every notification to ``deliver``. Either reconnects after a database failure;
    messages published while it is down are not streamed (the stored data and ``/fleet`` have
    them: live messages are a view, not a record).
    """

    def __init__(self, url: str, deliver: Callable[[list[str]], None]) -> None:
        self.url = _libpq_url(url)
        self.deliver = deliver
        self._outbox: queue.Queue[str | None] = queue.Queue(RELAY_BACKLOG)  # None: stop
        self._stop = threading.Event()
        self._listening = threading.Event()
        self._threads: list[threading.Thread] = []

    def start(self, timeout: float = 10.0) -> None:
        """Start both threads; returns once the listener listens (or after ``timeout``)."""
        for target, name in ((self._send_loop, "send"), (self._listen_loop, "listen")):
            thread = threading.Thread(target=target, name=f"driftnav-live-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        self._listening.wait(timeout)

    def stop(self) -> None:
        self._stop.set()
        with contextlib.suppress(queue.Full):  # full: the sender is not waiting for one
            self._outbox.put_nowait(None)
        for thread in self._threads:
            thread.join(timeout=10)

    def send(self, message: str) -> None:
        while True:
            try:
                self._outbox.put_nowait(message)
                return
            except queue.Full:
                with contextlib.suppress(queue.Empty):
                    self._outbox.get_nowait()  # drop the oldest

    def _batch(self, first: str) -> list[str]:
        """``first`` and whatever else is waiting, packed into JSON-array payloads."""
        payloads, current, size = [], [], 2
        message: str | None = first
        while message is not None:
            length = len(json.dumps(message)) + 1
            if length + 2 > PAYLOAD_BYTES:
                log.warning("live message of %s bytes is too large to relay; dropped", length)
            else:
                if current and size + length > PAYLOAD_BYTES:
                    payloads.append(json.dumps(current, separators=(",", ":")))
                    current, size = [], 2
                current.append(message)
                size += length
            if len(payloads) >= 50:
                break
            try:
                message = self._outbox.get_nowait()
            except queue.Empty:
                message = None
        if current:
            payloads.append(json.dumps(current, separators=(",", ":")))
        return payloads

    def _send_loop(self) -> None:
        import psycopg

        connection = None
        backoff = 0.5
        while not self._stop.is_set():
            first = self._outbox.get()
            if first is None:
                break
            payloads = self._batch(first)
            try:
                if connection is None or connection.closed:
                    connection = psycopg.connect(self.url, autocommit=True, connect_timeout=10)
                with connection.transaction():
                    for payload in payloads:
                        connection.execute("SELECT pg_notify(%s, %s)", (CHANNEL, payload))
                backoff = 0.5
            except psycopg.Error as error:
                log.warning("live relay: could not notify (%s); %s payloads dropped",
                            error, len(payloads))  # fmt: skip
                if connection is not None:
                    connection.close()
                connection = None
                self._stop.wait(backoff)
                backoff = min(backoff * 2, 5.0)
        if connection is not None:
            connection.close()

    def _listen_loop(self) -> None:
        import psycopg

        backoff = 0.5
        while not self._stop.is_set():
            try:
                with psycopg.connect(self.url, autocommit=True, connect_timeout=10) as connection:
                    connection.execute(f"LISTEN {CHANNEL}")
                    self._listening.set()
                    backoff = 0.5
                    while not self._stop.is_set():
                        for notify in connection.notifies(timeout=LISTEN_POLL_S):
                            self._received(notify.payload)
            except psycopg.Error as error:
                log.warning("live relay: listening failed (%s); reconnecting", error)
                self._stop.wait(backoff)
                backoff = min(backoff * 2, 5.0)

    def _received(self, payload: str) -> None:
        try:
            messages = json.loads(payload)
        except ValueError:
            log.warning("live relay: a notification on %s is not ours; ignored", CHANNEL)
            return
        if isinstance(messages, list):
            self.deliver([m for m in messages if isinstance(m, str)])
