"""Where solves run: an embedded process pool (default) or a Dask distributed cluster.

Both take ``submit(job_id, attempt, spec, flow_files)`` and return a future whose result is
:func:`app.jobs.task.run_solve`'s dict. While a solve runs its worker reports events
``("started", job_id, "host:pid")`` and ``("progress", job_id, percent)``; the dispatcher
drains them with :meth:`events`. A worker that dies makes its future raise
(``BrokenProcessPool`` here, ``KilledWorker`` or a lost-worker error from Dask): the
dispatcher re-queues the job.

The embedded pool starts its processes with ``spawn``: the level-set solver's OpenMP layer
is not safe to use after ``fork``.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import socket
from collections.abc import Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from app.jobs.task import run_solve

__all__ = ["DaskExecutor", "EmbeddedExecutor", "Executor", "make_executor"]

PROGRESS_TOPIC = "driftnav-progress"

Event = tuple[str, int, Any]


class Executor(Protocol):
    name: str

    def capacity(self) -> int: ...

    def submit(
        self, job_id: int, attempt: int, spec: Mapping[str, Any], flow_files: Mapping[str, bytes]
    ) -> Any: ...

    def events(self) -> list[Event]: ...

    def close(self) -> None: ...


def _drain(q: Any) -> list[Event]:
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out


class _Reporter:
    """Progress callback for the solver: sends whole percents, each once."""

    def __init__(self, job_id: int, send: Any) -> None:
        self.job_id = job_id
        self.send = send
        self.last = -1

    def __call__(self, fraction: float) -> None:
        percent = int(max(0.0, min(1.0, fraction)) * 100)
        if percent > self.last:
            self.last = percent
            self.send(("progress", self.job_id, percent))


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


# ------------------------------------------------------------------------------------------
# Embedded process pool

_events: Any = None  # the pool's event queue, set in each worker process


def _init_embedded(events: Any) -> None:
    global _events
    _events = events


def _run_embedded(job_id: int, spec: Mapping[str, Any], flow_files: Mapping[str, bytes]):
    _events.put(("started", job_id, _worker_name()))
    return run_solve(spec, flow_files, _Reporter(job_id, _events.put))


class EmbeddedExecutor:
    """A pool of ``workers`` solver processes on this machine."""

    name = "embedded"

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._context = multiprocessing.get_context("spawn")
        self._events = self._context.Queue()
        self._pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            self.workers,
            mp_context=self._context,
            initializer=_init_embedded,
            initargs=(self._events,),
        )

    def capacity(self) -> int:
        return self.workers

    def submit(
        self, job_id: int, attempt: int, spec: Mapping[str, Any], flow_files: Mapping[str, bytes]
    ) -> Future:
        try:
            return self._pool.submit(_run_embedded, job_id, spec, flow_files)
        except BrokenProcessPool:
            # A worker died: the pool is unusable; its other futures have failed already.
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            return self._pool.submit(_run_embedded, job_id, spec, flow_files)

    def events(self) -> list[Event]:
        return _drain(self._events)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._events.close()


# ------------------------------------------------------------------------------------------
# Dask distributed


def _run_dask(job_id: int, spec: Mapping[str, Any], flow_files: Mapping[str, bytes]):
    from distributed import get_worker

    worker = get_worker()

    def send(event: Event) -> None:
        worker.log_event(PROGRESS_TOPIC, list(event))

    send(("started", job_id, _worker_name()))
    return run_solve(spec, flow_files, _Reporter(job_id, send))


class DaskExecutor:
    """Solves as tasks on the Dask scheduler at ``address``; progress through its event log."""

    name = "dask"

    def __init__(self, address: str, *, timeout: float = 30.0) -> None:
        from distributed import Client

        self._events: queue.SimpleQueue[Event] = queue.SimpleQueue()
        self.client = Client(address, timeout=timeout, set_as_default=False)
        self.client.subscribe_topic(PROGRESS_TOPIC, self._on_event)

    def _on_event(self, event: tuple[float, list[Any]]) -> None:
        _, (kind, job_id, value) = event
        self._events.put((kind, job_id, value))

    def capacity(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def submit(
        self, job_id: int, attempt: int, spec: Mapping[str, Any], flow_files: Mapping[str, bytes]
    ) -> Any:
        return self.client.submit(
            _run_dask, job_id, spec, flow_files, key=f"driftnav-solve-{job_id}-{attempt}",
            pure=False,
        )  # fmt: skip

    def events(self) -> list[Event]:
        return _drain(self._events)

    def close(self) -> None:
        self.client.close()


def make_executor(dask_scheduler: str, workers: int) -> Executor:
    """Dask when a scheduler address is configured, else the embedded pool."""
    if dask_scheduler:
        return DaskExecutor(dask_scheduler)
    return EmbeddedExecutor(workers)
