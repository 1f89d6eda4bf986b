"""Liveness for load balancers and compose health checks (no auth)."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.deps import DB, DispatcherDep
from app.services.health import check_database

router = APIRouter(tags=["health"])


@router.get("/health")
def health(session: DB, dispatcher: DispatcherDep) -> dict[str, str]:
    check_database(session=session)
    return {"status": "ok", "executor": dispatcher.executor.name}
