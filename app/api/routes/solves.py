"""Solves and their jobs: enqueue per (tidal window × path choice), follow, cancel, retry."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, Query, Request, status
from sqlalchemy import select

from app.api.deps import DB, Planner, Viewer
from app.api.schemas import JobOut, PathId, QueryId, SolveRequest, SolveResponse
from app.db.models import Job, PathChoice, TidalWindow, utcnow
from app.jobs.states import JobStatus
from app.services.errors import Conflict, NotFound
from app.services.missions import get_mission
from app.services.solves import enqueue_solves, pick
from app.services.solves import retry_job as requeue

router = APIRouter(tags=["solves"])


def job_out(session, job: Job) -> JobOut:
    window = session.get(TidalWindow, job.window_id)
    choice = session.get(PathChoice, job.path_choice_id)
    return JobOut.model_validate(
        {
            **{k: getattr(job, k) for k in JobOut.model_fields if hasattr(job, k)},
            "window": window.name,
            "path_choice": choice.name,
        }
    )


def _job(session, job_id: int) -> Job:
    job = session.get(Job, job_id)
    if job is None:
        raise NotFound(f"no job with id {job_id}")
    return job


@router.post(
    "/missions/{mission_id}/solves",
    response_model=SolveResponse,
    status_code=status.HTTP_202_ACCEPTED,
)
def enqueue_mission_solves(
    request: Request, mission_id: PathId, body: SolveRequest, session: DB, _: Planner
) -> SolveResponse:
    """One job per (tidal window × path choice); unchanged inputs reuse the stored policy."""
    for names, field in ((body.windows, "windows"), (body.path_choices, "path_choices")):
        if names == []:
            raise HTTPException(
                status.HTTP_422_UNPROCESSABLE_CONTENT,
                f"{field} is empty: name at least one, or leave it out to solve them all",
            )
    mission = get_mission(session, mission_id)
    windows = pick(mission.windows, body.windows, "tidal windows")
    choices = pick(mission.path_choices, body.path_choices, "path choices")
    if not windows or not choices:
        raise Conflict(
            f"mission {mission.name!r} needs at least one tidal window and one path choice "
            "before it can be solved"
        )
    settings = request.app.state.settings
    jobs = enqueue_solves(
        session, mission, windows, choices, method=body.method,
        max_attempts=settings.job_max_attempts, max_cells=settings.max_cells,
        store=request.app.state.store, max_queued=settings.max_queued_jobs,
    )  # fmt: skip
    session.commit()
    request.app.state.dispatcher.wake()
    return SolveResponse(jobs=[job_out(session, j) for j in jobs])


@router.get("/jobs", response_model=list[JobOut])
def list_jobs(
    session: DB,
    _: Viewer,
    mission_id: QueryId = None,
    # The values, not the members, so a 422 lists plain strings, not <JobStatus.RUNNING: …>.
    status_: Literal[tuple(status.value for status in JobStatus)] | None = Query(
        None, alias="status"
    ),
    limit: int = Query(200, ge=1, le=1000),
) -> list[JobOut]:
    query = select(Job).order_by(Job.id.desc()).limit(limit)
    if mission_id is not None:
        query = query.where(Job.mission_id == mission_id)
    if status_ is not None:
        query = query.where(Job.status == status_)
    return [job_out(session, j) for j in session.scalars(query)]


@router.get("/jobs/{job_id}", response_model=JobOut)
def get_job(job_id: PathId, session: DB, _: Viewer) -> JobOut:
    return job_out(session, _job(session, job_id))


@router.post("/jobs/{job_id}/cancel", response_model=JobOut)
def cancel_job(request: Request, job_id: PathId, session: DB, _: Planner) -> JobOut:
    """Dismiss a queued or running job; a result that still arrives is dropped."""
    job = _job(session, job_id)
    job.dismiss(utcnow())
    session.commit()
    request.app.state.dispatcher.wake()
    return job_out(session, job)


@router.post("/jobs/{job_id}/retry", response_model=JobOut)
def retry_job(request: Request, job_id: PathId, session: DB, _: Planner) -> JobOut:
    """Queue a failed or dismissed job again with a fresh attempt budget, if its inputs are
    still current."""
    job = requeue(
        session, _job(session, job_id), max_queued=request.app.state.settings.max_queued_jobs
    )
    session.commit()
    request.app.state.dispatcher.wake()
    return job_out(session, job)
