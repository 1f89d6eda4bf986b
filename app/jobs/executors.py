"""Where solves run: an embedded process pool (default) or a Dask distributed cluster.

Both take ``submit(job_id, attempt, spec, flow_files)`` and return a future whose result is
:func:`app.jobs.task.run_solve`'s dict. While a solve runs its worker reports events
``("started", job_id, "host:pid")`` and ``("progress", job_id, percent)``; the dispatcher
drains them with :meth:`events`. A worker that dies makes its future raise
(``BrokenProcessPool`` here, ``KilledWorker`` or a lost-worker error from Dask): the
dispatcher re-queues the job.

A Dask scheduler can go away too. The client then cancels every future it holds (the
dispatcher re-queues those jobs, one attempt each) and reconnects for ``timeout`` seconds,
after which it closes. While it is not connected :meth:`DaskExecutor.capacity` is 0, so no job
is claimed that could not run; a closed client is replaced by a new one, and a scheduler that
is new (restarted) is subscribed to the progress topic again, since it knows nothing of the
old subscription.

The embedded pool starts its processes from a ``forkserver`` that has imported the solver
(:data:`WORKER_PRELOAD`): a worker is a fork of that clean, single-threaded process, ready in
milliseconds instead of the ~2 s a ``spawn`` worker spends importing numpy, scipy, shapely and
numba. A plain ``fork`` of the API process would not be safe: the level-set solver's OpenMP
layer (and the API's own threads) must not be forked mid-use, and the forkserver never runs
either.
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection
import os
import queue
import socket
import threading
import time
from collections.abc import Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from app.jobs.task import run_solve

__all__ = ["DaskExecutor", "EmbeddedExecutor", "Executor", "make_executor"]

PROGRESS_TOPIC = "driftnav-progress"

log = logging.getLogger(__name__)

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


WORKER_NICENESS = 10
"""Added to an embedded worker's niceness: a solve uses every core it can get, and on the API's
machine the requests (telemetry from the water, health checks) come first. At 10 a worker gets
about a tenth of a core the API process wants, and all of what it leaves idle."""


WORKER_PRELOAD = ["app.jobs.task"]
"""What the forkserver imports once, so that every worker forked from it starts with it."""


def _init_embedded(events: Any) -> None:
    global _events
    _events = events
    os.nice(WORKER_NICENESS)
    threading.Thread(target=_exit_with_parent, daemon=True).start()


def _exit_with_parent() -> None:
    """Ends this worker once the API process that started it is gone (killed with SIGKILL,
    or crashed before it could stop the pool).

    multiprocessing hands every child a sentinel of its parent, the end of a pipe that only
    the parent holds open: it becomes readable when the parent dies, however it dies. Not
    ``os.getppid()``: a worker is a child of the forkserver, which stays up while any of its
    children runs. Not ``prctl(PR_SET_PDEATHSIG)``: that signal fires when the parent *thread*
    that started the worker ends, and it is Linux-only. The solver's kernels release the GIL
    (numba ``nogil``), so the wait ends during a solve too."""
    multiprocessing.connection.wait([multiprocessing.parent_process().sentinel])
    os._exit(1)


def _run_embedded(job_id: int, spec: Mapping[str, Any], flow_files: Mapping[str, bytes]):
    _events.put(("started", job_id, _worker_name()))
    return run_solve(spec, flow_files, _Reporter(job_id, _events.put))


CLOSE_TIMEOUT_S = 5.0
"""Longest wait for the embedded workers to end on SIGTERM before they are killed."""


class EmbeddedExecutor:
    """A pool of ``workers`` solver processes on this machine; each ends by itself when the
    API process dies (:func:`_exit_with_parent`)."""

    name = "embedded"

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._context = multiprocessing.get_context("forkserver")
        self._context.set_forkserver_preload(WORKER_PRELOAD)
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

    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Stop the pool within ``timeout`` seconds: queued solves are cancelled and running
        ones abandoned (SIGTERM, then SIGKILL); their jobs' leases lapse and another process
        (or this one's next start) runs them again."""
        processes = list((self._pool._processes or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
        deadline = time.monotonic() + timeout
        for process in processes:
            process.join(max(0.0, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
                process.join(1.0)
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

    def __init__(
        self, address: str, *, timeout: float = 30.0, probe_s: float = 5.0, retry_s: float = 5.0
    ) -> None:
        self.address = address
        self.timeout = timeout  # to connect, and how long a lost connection is retried
        self.probe_s = probe_s  # longest wait for the scheduler in one dispatcher round
        self.retry_s = retry_s  # between attempts to replace a closed client
        self._events: queue.SimpleQueue[Event] = queue.SimpleQueue()
        self._retry_at = 0.0
        self._scheduler_id: str | None = None
        self._connect(timeout)

    def _connect(self, timeout: float) -> None:
        from distributed import Client

        self.client = Client(self.address, timeout=timeout, set_as_default=False)
        self.client.subscribe_topic(PROGRESS_TOPIC, self._on_event)
        self._scheduler_id = None  # capacity() reads it from the scheduler

    def _on_event(self, event: tuple[float, list[Any]]) -> None:
        _, (kind, job_id, value) = event
        self._events.put((kind, job_id, value))

    def _usable_client(self) -> Any:
        """The client if it is connected; a new one if the old one gave up reconnecting
        (tried every ``retry_s``); else None."""
        from distributed.core import Status  # the Client's status strings are these values

        if self.client.status == Status.running.value:
            return self.client
        gone = (Status.closing.value, Status.closed.value)
        if self.client.status not in gone or time.monotonic() < self._retry_at:
            return None  # still reconnecting on its own, or tried a moment ago
        self._retry_at = time.monotonic() + self.retry_s
        try:
            self.client.close()
            self._connect(self.probe_s)
        except Exception as exc:
            log.warning("Dask scheduler %s unreachable: %s", self.address, exc)
            return None
        log.warning("reconnected to the Dask scheduler %s with a new client", self.address)
        return self.client

    def capacity(self) -> int:
        """The cluster's threads (at least 1, so that an adaptive cluster sees work); 0 while
        the scheduler is unreachable."""
        client = self._usable_client()
        if client is None:
            return 0
        try:
            info = client.sync(
                client.scheduler.identity, n_workers=0, callback_timeout=self.probe_s
            )
        except Exception as exc:  # lost just now: the client notices and reconnects
            log.warning("Dask scheduler %s did not answer: %s", self.address, exc)
            return 0
        if info["id"] != self._scheduler_id:
            if self._scheduler_id is not None:
                log.warning("Dask scheduler %s was restarted; resubscribing", self.address)
                client.subscribe_topic(PROGRESS_TOPIC, self._on_event)
            self._scheduler_id = info["id"]
        return max(1, int(info["total_threads"]))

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
