"""Job states and the moves between them, one definition for the routes, the services and the
dispatcher. States are named as in OGC API - Processes; the moves:

- claim: accepted → running (a dispatcher takes it; each claim counts an attempt)
- succeed: running → successful
- fail: running → failed (bad input, which no retry can fix)
- requeue_or_fail: running → accepted, or failed once ``max_attempts`` runs were made
- dismiss: accepted or running → dismissed (a cancel)
- retry: failed or dismissed → accepted, with a fresh attempt budget

A state is spelled only here (``tests/web/test_job_states.py`` greps ``app/`` for the
strings). The moves are methods of the job row (``JobTransitions`` is a mixin of
``app.db.models.Job``), so this module imports nothing of ``app``: the row's module imports it.
"""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any, Self

from sqlalchemy import update
from sqlalchemy.orm import Session

__all__ = ["ACTIVE", "RETRYABLE", "IllegalTransition", "JobStatus", "JobTransitions"]


class JobStatus(StrEnum):
    """A job's state as stored in ``jobs.status`` and answered by the API."""

    ACCEPTED = "accepted"
    RUNNING = "running"
    SUCCESSFUL = "successful"
    FAILED = "failed"
    DISMISSED = "dismissed"


ACTIVE = (JobStatus.ACCEPTED, JobStatus.RUNNING)
"""In the solve queue: counted against its limit, and what a cancel dismisses."""
RETRYABLE = (JobStatus.FAILED, JobStatus.DISMISSED)
"""Ended without a result, so an operator may queue them again."""


class IllegalTransition(Exception):
    """A job asked to move where its state does not lead (say, a retry of a running job);
    the API answers 409."""


class JobTransitions:
    """The moves of a job row. Each checks the state it leaves, so no layer can, say, retry a
    running job; the dispatcher moves only the run it started (:meth:`is_run`)."""

    @classmethod
    def claim(
        cls, session: Session, job_id: int, *, worker: str, now: datetime, lease_until: datetime
    ) -> Self | None:
        """accepted → running, counting an attempt; None when the job is no longer accepted.
        A conditional UPDATE, so of several dispatchers sharing the database one wins."""
        claimed = session.execute(
            update(cls)
            .where(cls.id == job_id, cls.status == JobStatus.ACCEPTED)
            .values(
                status=JobStatus.RUNNING,
                attempts=cls.attempts + 1,
                worker=worker,
                lease_expires_at=lease_until,
                started_at=now,
                progress=0,
            )
        ).rowcount
        return session.get(cls, job_id) if claimed == 1 else None

    def is_run(self, attempt: int) -> bool:
        """Whether the job is still running ``attempt``: not dismissed or re-queued since."""
        return self.status == JobStatus.RUNNING and self.attempts == attempt

    def succeed(self, policy_id: int, timings: dict[str, Any], now: datetime) -> None:
        """running → successful, pointing at the policy the run stored."""
        self._leave((JobStatus.RUNNING,), "succeed")
        self.status, self.progress, self.error = JobStatus.SUCCESSFUL, 100, None
        self.policy_id, self.timings = policy_id, timings
        self.finished_at, self.lease_expires_at = now, None

    def fail(self, error: str, now: datetime) -> None:
        """running → failed for good (bad input fails the same way on every attempt)."""
        self._leave((JobStatus.RUNNING,), "fail")
        self.status, self.error, self.finished_at = JobStatus.FAILED, error, now
        self.worker = self.lease_expires_at = None

    def requeue_or_fail(self, error: str, now: datetime) -> None:
        """running → accepted for another attempt (a lost worker, an unexpected error), or →
        failed once ``max_attempts`` runs were made."""
        self._leave((JobStatus.RUNNING,), "re-queue")
        if self.attempts >= self.max_attempts:
            self.fail(f"gave up after {self.attempts} attempts: {error}", now)
            return
        self.status, self.error, self.progress = JobStatus.ACCEPTED, error, 0
        self.worker = self.lease_expires_at = None

    def dismiss(self, now: datetime) -> None:
        """accepted or running → dismissed (a cancel); a result that still arrives is dropped."""
        self._leave(ACTIVE, "cancel")
        self.status, self.finished_at, self.lease_expires_at = JobStatus.DISMISSED, now, None

    def check_retry(self) -> None:
        """IllegalTransition unless the job may retry: callers check before their other
        refusals, so a running job is refused for its state first."""
        self._leave(RETRYABLE, "retry")

    def retry(self) -> None:
        """failed or dismissed → accepted, with a fresh attempt budget."""
        self.check_retry()
        self.status, self.attempts, self.progress = JobStatus.ACCEPTED, 0, 0
        self.error = self.finished_at = self.started_at = self.worker = None

    def _leave(self, allowed: tuple[JobStatus, ...], action: str) -> None:
        if self.status not in allowed:
            raise IllegalTransition(
                f"job {self.id} is {self.status}; only {' or '.join(allowed)} jobs {action}"
            )
