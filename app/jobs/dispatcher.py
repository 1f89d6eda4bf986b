"""The dispatcher: moves job rows through their states and feeds the executor.

The database is the durable truth. A job is claimed by a conditional update
(``accepted → running`` only if still accepted), so several API processes can share one
database without running a job twice. While it runs the dispatcher renews its lease; a
``running`` job whose lease lapsed belonged to a process that died (a server restart, a
crashed host) and goes back to ``accepted``. A failure is retried until ``max_attempts``
runs have been made, except bad input, which no retry can fix.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import threading
import traceback
import uuid
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from app.core.errors import CoreError
from app.db.models import FlowFile, Job, Policy
from app.jobs.executors import Executor
from app.jobs.states import JobStatus
from app.store import BlobStore, StorageFull, sha256_hex

__all__ = ["Dispatcher", "json_safe"]

log = logging.getLogger(__name__)


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats as ``None`` (JSON, and PostgreSQL, have no inf)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def _now() -> datetime:
    return datetime.now(UTC)


class Dispatcher:
    """Claims accepted jobs, submits them, stores results; one per API process."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        executor: Executor,
        store: BlobStore,
        *,
        lease_s: float,
        poll_s: float,
        clock: Callable[[], datetime] = _now,
    ) -> None:
        self.sessions = sessions
        self.executor = executor
        self.store = store
        self.lease = timedelta(seconds=lease_s)
        self.poll_s = poll_s
        self.clock = clock
        self.name = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._running: dict[int, tuple[int, Any]] = {}  # job id → (attempt, future)
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ----------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="driftnav-dispatcher", daemon=True)
        self._thread.start()

    def wake(self) -> None:
        """Look for work now (a job was just enqueued)."""
        self._wake.set()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        self.executor.close()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.step()
            except Exception:  # keep dispatching; the error is logged with its traceback
                log.exception("dispatcher step failed")
            self._wake.wait(self.poll_s)
            self._wake.clear()

    # -- one round ------------------------------------------------------------------------

    def step(self) -> None:
        """Reclaim orphans, drop dismissed jobs, apply worker events, collect results, renew
        leases, claim work."""
        self._reclaim_orphans()
        self._drop_dismissed()
        self._apply_events()
        self._collect()
        self._renew_leases()
        self._claim()

    def _reclaim_orphans(self) -> None:
        now = self.clock()
        with self.sessions.begin() as s:
            query = select(Job).where(Job.status == JobStatus.RUNNING, Job.lease_expires_at < now)
            if self._running:
                query = query.where(Job.id.not_in(list(self._running)))
            orphans = s.scalars(query.with_for_update()).all()
            for job in orphans:
                log.warning("job %s: lease of %s lapsed; re-queued", job.id, job.worker)
                job.requeue_or_fail(f"worker {job.worker} was lost", now)

    def _apply_events(self) -> None:
        events = self.executor.events()
        if not events:
            return
        latest: dict[int, dict[str, Any]] = {}
        for kind, job_id, value in events:
            if job_id not in self._running:
                continue
            if kind == "started":
                latest.setdefault(job_id, {})["worker"] = str(value)[:128]
            elif kind == "progress":
                latest.setdefault(job_id, {})["progress"] = min(int(value), 99)
        with self.sessions.begin() as s:
            for job_id, values in latest.items():
                s.execute(
                    update(Job)
                    .where(Job.id == job_id, Job.status == JobStatus.RUNNING)
                    .values(**values)
                )

    def _collect(self) -> None:
        for job_id, (attempt, future) in list(self._running.items()):
            if not future.done():
                continue
            del self._running[job_id]
            try:
                self._succeeded(job_id, attempt, future.result())
            except Exception as exc:  # the solve, or storing its result (disk full, DB down)
                self._failed(job_id, attempt, exc)

    def _failed(self, job_id: int, attempt: int, exc: BaseException) -> None:
        now = self.clock()
        message = str(exc) or type(exc).__name__
        with self.sessions.begin() as s:
            job = s.get(Job, job_id, with_for_update=True)
            if job is None or not job.is_run(attempt):
                return  # dismissed or re-queued meanwhile
            if isinstance(exc, CoreError):  # bad input: the same inputs fail the same way
                job.fail(message, now)
                return
            log.warning(
                "job %s attempt %s failed: %s",
                job_id, attempt, "".join(traceback.format_exception_only(exc)).strip(),
            )  # fmt: skip
            job.requeue_or_fail(f"{type(exc).__name__}: {message}", now)

    def _succeeded(self, job_id: int, attempt: int, result: dict[str, Any]) -> None:
        with self.sessions() as s:
            job = s.get(Job, job_id)
            if job is None or not job.is_run(attempt):
                return
        # Files first, each written whole; the rows that point at them come after.
        sha = self._store_files(result)
        now = self.clock()
        with self.sessions.begin() as s:
            job = s.get(Job, job_id, with_for_update=True)
            if job is None or not job.is_run(attempt):
                return
            policy = Policy(
                mission_id=job.mission_id,
                window_id=job.window_id,
                path_choice_id=job.path_choice_id,
                inputs_hash=job.inputs_hash,
                sha256=sha,
                size=len(result["policy"]),
                method=job.method,
                feasibility=json_safe(result["feasibility"]),
                timings=json_safe(result["timings"]),
                preview=json_safe(result["preview"]),
                created_at=now,
            )
            s.add(policy)
            s.flush()
            job.succeed(policy.id, json_safe(result["timings"]), now)

    def _store_files(self, result: dict[str, Any]) -> str:
        """Write a result's policy file, contours and previews; returns the policy's SHA-256.
        On a full disk the files this call created are removed again (those that were there
        before stay: a stored policy may share them) and StorageFull is raised."""
        sha = sha256_hex(result["policy"])
        files = [("policies", result["policy"], ""),
                 ("contours", _json_bytes(result["contours"]), ".geojson")]  # fmt: skip
        files += [("previews", png, f".{layer}.png") for layer, png in result["previews"].items()]
        created: list[Path] = []
        try:
            for kind, data, suffix in files:
                path = self.store.path(kind, sha, suffix)
                existed = path.exists()
                self.store.put(kind, data, suffix, digest=sha)
                if not existed:
                    created.append(path)
        except StorageFull:
            for path in created:
                path.unlink(missing_ok=True)
            raise
        return sha

    def _renew_leases(self) -> None:
        if not self._running:
            return
        with self.sessions.begin() as s:
            s.execute(
                update(Job)
                .where(Job.id.in_(list(self._running)), Job.status == JobStatus.RUNNING)
                .values(lease_expires_at=self.clock() + self.lease)
            )

    def _claim(self) -> None:
        free = self.executor.capacity() - len(self._running)
        if free <= 0:
            return
        with self.sessions() as s:
            candidates = s.scalars(
                select(Job.id).where(Job.status == JobStatus.ACCEPTED).order_by(Job.id).limit(free)
            ).all()
        for job_id in candidates:
            now = self.clock()
            with self.sessions.begin() as s:
                job = Job.claim(s, job_id, worker=self.name, now=now, lease_until=now + self.lease)
                if job is None:
                    continue  # another dispatcher took it
                attempt, spec = job.attempts, job.spec
                shas = _flow_shas(spec)
                files = s.scalars(
                    select(FlowFile).where(
                        FlowFile.mission_id == job.mission_id, FlowFile.sha256.in_(shas)
                    )
                ).all()
            try:
                flow_files = {f.sha256: self.store.get("flows", f.sha256) for f in files}
                future = self.executor.submit(job_id, attempt, spec, flow_files)
            except Exception as exc:
                self._running.pop(job_id, None)
                self._failed(job_id, attempt, exc)
                continue
            self._running[job_id] = (attempt, future)

    def _drop_dismissed(self) -> None:
        """Stop waiting for jobs dismissed (or re-queued) since they were submitted."""
        if not self._running:
            return
        with self.sessions() as s:
            rows = s.execute(
                select(Job.id, Job.status, Job.attempts).where(Job.id.in_(list(self._running)))
            ).all()
        current = {job_id: (status, attempts) for job_id, status, attempts in rows}
        for job_id, (attempt, future) in list(self._running.items()):
            if current.get(job_id) != (JobStatus.RUNNING, attempt):
                del self._running[job_id]
                future.cancel()


def _flow_shas(spec: dict[str, Any]) -> list[str]:
    flow = spec["window"]["flow"]
    return [flow["sha256"]] if flow.get("kind") == "file" else []


def _json_bytes(obj: Any) -> bytes:
    return json.dumps(json_safe(obj), separators=(",", ":")).encode("utf-8")
