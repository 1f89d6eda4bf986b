"""Enqueue solves: one job per (tidal window × path choice), reusing unchanged results; retry
a job only while its inputs are still the mission's current ones."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, inspect, select
from sqlalchemy.orm import Session

from app.core.spec import inputs_hash
from app.db.models import FlowFile, Job, Mission, PathChoice, Policy, TidalWindow, utcnow
from app.jobs.states import ACTIVE, JobStatus
from app.services.errors import Busy, Conflict, NotFound
from app.services.missions import choice_spec, get_mission, mission_spec, window_spec
from app.store import BlobStore, CorruptBlob

__all__ = [
    "built_from_current_inputs",
    "cancel_job",
    "check_queue",
    "current_inputs_hash",
    "enqueue_solves",
    "get_job",
    "job_by_id",
    "job_record",
    "list_jobs",
    "pick",
    "retry_job",
    "retry_job_by_id",
    "solve_mission",
]


def pick(items: Sequence, names: Sequence[str] | None, what: str) -> list:
    """The rows named (all when ``names`` is None), or a NotFound naming the unknown ones."""
    if names is None:
        return list(items)
    by_name = {item.name: item for item in items}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise NotFound(f"unknown {what} {unknown}; known: {sorted(by_name)}")
    return [by_name[n] for n in dict.fromkeys(names)]


def check_queue(session: Session, adding: int, max_queued: int | None) -> None:
    """Busy (429) when ``adding`` more jobs would put more than ``max_queued`` jobs in the
    queue (accepted or running, all missions)."""
    if max_queued is None or adding == 0:
        return
    queued = session.scalar(select(func.count()).select_from(Job).where(Job.status.in_(ACTIVE)))
    if queued + adding > max_queued:
        raise Busy(
            f"the solve queue holds {queued} jobs (accepted or running) and takes at most "
            f"{max_queued}; this request would add {adding}: nothing was queued, wait for "
            "jobs to finish or cancel some"
        )


def enqueue_solves(
    session: Session,
    mission: Mission,
    windows: Sequence[TidalWindow],
    choices: Sequence[PathChoice],
    *,
    method: str,
    max_attempts: int,
    max_cells: int,
    store: BlobStore,
    max_queued: int | None = None,
) -> list[Job]:
    """Jobs for every (window, choice): an active job with the same inputs is returned as is;
    a stored policy with the same inputs (and its file present) gives a ``reused`` job that
    is already successful; otherwise a new ``accepted`` job. All or nothing: Busy when the
    new accepted jobs would exceed ``max_queued`` (``check_queue``). The caller commits."""
    mission_part = mission_spec(mission)
    flow_files = {
        f.id: f for f in session.scalars(select(FlowFile).where(FlowFile.mission_id == mission.id))
    }
    jobs = []
    for window in windows:
        window_part = window_spec(window, flow_files.get(window.flow_file_id))
        for choice in choices:
            choice_part = choice_spec(choice)
            digest = inputs_hash(mission_part, choice_part, window_part, method)
            active = _active_job(session, digest, window.id, choice.id)
            if active is not None:
                jobs.append(active)
                continue
            job = Job(
                mission_id=mission.id,
                window_id=window.id,
                path_choice_id=choice.id,
                method=method,
                inputs_hash=digest,
                spec={
                    "mission": mission_part,
                    "choice": choice_part,
                    "window": window_part,
                    "method": method,
                    "max_cells": max_cells,
                },
                max_attempts=max_attempts,
                created_at=utcnow(),
            )
            stored = _stored_policy(session, digest, window, choice, store)
            if stored is not None:
                job.status, job.progress, job.reused = JobStatus.SUCCESSFUL, 100, True
                job.policy_id, job.finished_at = stored.id, job.created_at
                job.timings = stored.timings
            jobs.append(job)
    new = [job for job in jobs if job.id is None]
    check_queue(session, sum(job.status != JobStatus.SUCCESSFUL for job in new), max_queued)
    session.add_all(new)
    session.flush()
    return jobs


def current_inputs_hash(
    session: Session, window: TidalWindow, choice: PathChoice, method: str
) -> str:
    """The inputs hash a solve of (``window``, ``choice``) by ``method`` would have now."""
    flow_file = session.get(FlowFile, window.flow_file_id) if window.flow_file_id else None
    return inputs_hash(
        mission_spec(session.get(Mission, window.mission_id)),
        choice_spec(choice),
        window_spec(window, flow_file),
        method,
    )


def built_from_current_inputs(
    session: Session, policy: Policy, window: TidalWindow, choice: PathChoice
) -> bool:
    """Whether ``policy`` is what a solve of (``window``, ``choice``) would build now."""
    return policy.inputs_hash == current_inputs_hash(session, window, choice, policy.method)


def retry_job(session: Session, job: Job, *, max_queued: int | None = None) -> Job:
    """Queue a failed or dismissed job again with a fresh attempt budget. Refused when the
    mission, window or path choice changed since it was enqueued (its result would then be
    the newest policy of that window, for inputs no longer current) or when another job is
    solving the same inputs. The caller commits."""
    job.check_retry()
    window = session.get(TidalWindow, job.window_id)
    choice = session.get(PathChoice, job.path_choice_id)
    if current_inputs_hash(session, window, choice, job.method) != job.inputs_hash:
        raise Conflict(
            f"job {job.id}'s inputs changed since it was enqueued (mission, tidal window "
            f"{window.name!r} or path choice {choice.name!r} edited); post a new solve instead"
        )
    active = _active_job(session, job.inputs_hash, job.window_id, job.path_choice_id)
    if active is not None:
        raise Conflict(f"job {active.id} is solving the same inputs already")
    check_queue(session, 1, max_queued)
    job.retry()
    return job


def _active_job(session: Session, digest: str, window_id: int, choice_id: int) -> Job | None:
    return session.scalar(
        select(Job).where(
            Job.inputs_hash == digest,
            Job.window_id == window_id,
            Job.path_choice_id == choice_id,
            Job.status.in_(ACTIVE),
        )
    )


def _stored_policy(
    session: Session, digest: str, window: TidalWindow, choice: PathChoice, store: BlobStore
) -> Policy | None:
    """The newest policy built from these inputs whose file is present and intact: a
    damaged file must be rebuilt, not handed out again as a fresh result."""
    policies = session.scalars(
        select(Policy)
        .where(
            Policy.inputs_hash == digest,
            Policy.window_id == window.id,
            Policy.path_choice_id == choice.id,
        )
        .order_by(Policy.id.desc())
    )
    for policy in policies:
        try:
            store.get("policies", policy.sha256)
        except (FileNotFoundError, CorruptBlob):
            continue
        return policy
    return None


# -- what the routes call --------------------------------------------------------------------


def job_record(session: Session, job: Job) -> dict[str, Any]:
    """A job's columns with its window's and path choice's names (``window``,
    ``path_choice``), as the API answers it."""
    record = {attr.key: getattr(job, attr.key) for attr in inspect(Job).column_attrs}
    record["window"] = session.get(TidalWindow, job.window_id).name
    record["path_choice"] = session.get(PathChoice, job.path_choice_id).name
    return record


def get_job(session: Session, job_id: int) -> Job:
    job = session.get(Job, job_id)
    if job is None:
        raise NotFound(f"no job with id {job_id}")
    return job


def solve_mission(
    *, session: Session, mission_id: int, windows: Sequence[str] | None,
    path_choices: Sequence[str] | None, method: str, max_attempts: int, max_cells: int,
    store: BlobStore, max_queued: int | None,
) -> list[dict[str, Any]]:  # fmt: skip
    """:func:`enqueue_solves` for the named windows and path choices (None: all), committed;
    the jobs' records (:func:`job_record`)."""
    mission = get_mission(session, mission_id)
    chosen_windows = pick(mission.windows, windows, "tidal windows")
    choices = pick(mission.path_choices, path_choices, "path choices")
    if not chosen_windows or not choices:
        raise Conflict(
            f"mission {mission.name!r} needs at least one tidal window and one path choice "
            "before it can be solved"
        )
    jobs = enqueue_solves(
        session, mission, chosen_windows, choices, method=method, max_attempts=max_attempts,
        max_cells=max_cells, store=store, max_queued=max_queued,
    )  # fmt: skip
    session.commit()
    return [job_record(session, j) for j in jobs]


def list_jobs(
    *, session: Session, mission_id: int | None, status: str | None, limit: int
) -> list[dict[str, Any]]:
    """The newest ``limit`` jobs' records, of one mission and in one state when given."""
    query = select(Job).order_by(Job.id.desc()).limit(limit)
    if mission_id is not None:
        query = query.where(Job.mission_id == mission_id)
    if status is not None:
        query = query.where(Job.status == status)
    return [job_record(session, j) for j in session.scalars(query)]


def job_by_id(*, session: Session, job_id: int) -> dict[str, Any]:
    return job_record(session, get_job(session, job_id))


def cancel_job(*, session: Session, job_id: int) -> dict[str, Any]:
    """Dismiss a queued or running job (``JobTransitions.dismiss``), committed."""
    job = get_job(session, job_id)
    job.dismiss(utcnow())
    session.commit()
    return job_record(session, job)


def retry_job_by_id(*, session: Session, job_id: int, max_queued: int | None) -> dict[str, Any]:
    """:func:`retry_job`, committed."""
    job = retry_job(session, get_job(session, job_id), max_queued=max_queued)
    session.commit()
    return job_record(session, job)
