"""Solves and their jobs: enqueue per (tidal window × path choice), follow, cancel, retry."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, HTTPException, Query, status

from app.api.deps import DB, DispatcherDep, Planner, SettingsDep, StoreDep, Viewer
from app.api.schemas import JobOut, PathId, QueryId, SolveRequest, SolveResponse
from app.jobs.states import JobStatus
from app.services import solves

router = APIRouter(tags=["solves"])


@router.post(
    "/missions/{mission_id}/solves",
    response_model=SolveResponse,
    status_code=status.HTTP_202_ACCEPTED,
)
def enqueue_mission_solves(
    mission_id: PathId,
    body: SolveRequest,
    session: DB,
    settings: SettingsDep,
    store: StoreDep,
    dispatcher: DispatcherDep,
    _: Planner,
) -> SolveResponse:
    """One job per (tidal window × path choice); unchanged inputs reuse the stored policy."""
    for names, field in ((body.windows, "windows"), (body.path_choices, "path_choices")):
        if names == []:
            raise HTTPException(
                status.HTTP_422_UNPROCESSABLE_CONTENT,
                f"{field} is empty: name at least one, or leave it out to solve them all",
            )
    jobs = solves.solve_mission(
        session=session, mission_id=mission_id, windows=body.windows,
        path_choices=body.path_choices, method=body.method,
        max_attempts=settings.job_max_attempts, max_cells=settings.max_cells, store=store,
        max_queued=settings.max_queued_jobs,
    )  # fmt: skip
    dispatcher.wake()
    return SolveResponse(jobs=[JobOut.model_validate(j) for j in jobs])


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
    jobs = solves.list_jobs(session=session, mission_id=mission_id, status=status_, limit=limit)
    return [JobOut.model_validate(j) for j in jobs]


@router.get("/jobs/{job_id}", response_model=JobOut)
def get_job(job_id: PathId, session: DB, _: Viewer) -> JobOut:
    return JobOut.model_validate(solves.job_by_id(session=session, job_id=job_id))


@router.post("/jobs/{job_id}/cancel", response_model=JobOut)
def cancel_job(job_id: PathId, session: DB, dispatcher: DispatcherDep, _: Planner) -> JobOut:
    """Dismiss a queued or running job; a result that still arrives is dropped."""
    job = solves.cancel_job(session=session, job_id=job_id)
    dispatcher.wake()
    return JobOut.model_validate(job)


@router.post("/jobs/{job_id}/retry", response_model=JobOut)
def retry_job(
    job_id: PathId, session: DB, settings: SettingsDep, dispatcher: DispatcherDep, _: Planner
) -> JobOut:
    """Queue a failed or dismissed job again with a fresh attempt budget, if its inputs are
    still current."""
    job = solves.retry_job_by_id(
        session=session, job_id=job_id, max_queued=settings.max_queued_jobs
    )
    dispatcher.wake()
    return JobOut.model_validate(job)
