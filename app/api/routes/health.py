"""Liveness for load balancers and compose health checks (no auth)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from sqlalchemy import text

from app.api.deps import DB

router = APIRouter(tags=["health"])


@router.get("/health")
def health(request: Request, session: DB) -> dict[str, str]:
    session.execute(text("SELECT 1"))
    return {"status": "ok", "executor": request.app.state.dispatcher.executor.name}
