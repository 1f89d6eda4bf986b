"""Errors as people read them: a 4xx with one ``detail`` sentence naming what is wrong."""

from __future__ import annotations

import math
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import IntegrityError

from app.core.errors import CoreError
from app.services.errors import Busy, Conflict, Forbidden, NotFound
from app.store import CorruptBlob
from app.telemetry import MalformedTelemetry

__all__ = ["Conflict", "NotFound", "install"]


def _finite(value: Any) -> Any:
    """``value`` with non-finite floats as strings: a refused NaN or infinity echoed back in
    a validation error must not make the error itself unencodable (a 500)."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def install(app: FastAPI) -> None:
    def reply(code: int):
        async def handler(request: Request, exc: Exception) -> JSONResponse:
            return JSONResponse({"detail": str(exc)}, status_code=code)

        return handler

    app.add_exception_handler(NotFound, reply(status.HTTP_404_NOT_FOUND))
    app.add_exception_handler(Conflict, reply(status.HTTP_409_CONFLICT))
    app.add_exception_handler(Forbidden, reply(status.HTTP_403_FORBIDDEN))
    app.add_exception_handler(MalformedTelemetry, reply(status.HTTP_400_BAD_REQUEST))
    app.add_exception_handler(CoreError, reply(status.HTTP_422_UNPROCESSABLE_CONTENT))
    app.add_exception_handler(CorruptBlob, reply(status.HTTP_500_INTERNAL_SERVER_ERROR))

    async def busy(request: Request, exc: Exception) -> JSONResponse:
        return JSONResponse(
            {"detail": str(exc)},
            status_code=status.HTTP_429_TOO_MANY_REQUESTS,
            headers={"Retry-After": "10"},
        )

    app.add_exception_handler(Busy, busy)

    async def invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        """One sentence per problem, naming the field; the structured list stays in ``errors``."""
        problems = []
        for error in exc.errors():
            where = ".".join(str(part) for part in error["loc"] if part != "body") or "body"
            problems.append(f"{where}: {error['msg']}")
        return JSONResponse(
            {"detail": "; ".join(problems), "errors": _finite(jsonable_encoder(exc.errors()))},
            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
        )

    app.add_exception_handler(RequestValidationError, invalid_request)

    async def integrity(request: Request, exc: IntegrityError) -> JSONResponse:
        return JSONResponse(
            {"detail": "that conflicts with a stored record (a name already in use?)"},
            status_code=status.HTTP_409_CONFLICT,
        )

    app.add_exception_handler(IntegrityError, integrity)
