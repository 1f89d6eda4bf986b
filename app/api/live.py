"""Live fan-out of fixes and events to server-sent-event subscribers in this process.

Publishers run in worker threads (request handlers, the event deriver); subscribers are
asyncio queues on the server's event loop. A subscriber that falls behind loses its oldest
messages, never blocks a publisher. With several server processes each streams what it
ingested itself (see the README's limits).
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import AsyncIterator
from typing import Any

__all__ = ["Broker"]

QUEUE_SIZE = 1000
HEARTBEAT_S = 15.0


class Broker:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subscribers: set[asyncio.Queue] = set()
        self._loop: asyncio.AbstractEventLoop | None = None

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def publish(self, kind: str, data: dict[str, Any]) -> None:
        """Send ``data`` as an SSE message of type ``kind`` to every subscriber (any thread)."""
        if self._loop is None:
            return
        message = f"event: {kind}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"
        with self._lock:
            queues = list(self._subscribers)
        for q in queues:
            self._loop.call_soon_threadsafe(_offer, q, message)

    async def stream(self) -> AsyncIterator[str]:
        """Messages for one subscriber, with a comment line as heartbeat when idle."""
        q: asyncio.Queue = asyncio.Queue(QUEUE_SIZE)
        with self._lock:
            self._subscribers.add(q)
        try:
            yield ": connected\n\n"
            while True:
                try:
                    yield await asyncio.wait_for(q.get(), HEARTBEAT_S)
                except TimeoutError:
                    yield ": heartbeat\n\n"
        finally:
            with self._lock:
                self._subscribers.discard(q)

    @property
    def subscribers(self) -> int:
        return len(self._subscribers)


def _offer(q: asyncio.Queue, message: str) -> None:
    if q.full():
        q.get_nowait()  # drop the oldest rather than stall
    q.put_nowait(message)
