"""The error bodies every operation documents (``app.api.responses``)."""

from __future__ import annotations

from typing import Any

from pydantic import (
    BaseModel,
)


class Problem(BaseModel):
    """Every error: one sentence saying what is wrong and what to change."""

    detail: str


class ValidationProblem(Problem):
    """A 422 from request validation also lists each problem (field location, message, type);
    a 422 from a domain check has ``detail`` only."""

    errors: list[dict[str, Any]] | None = None
