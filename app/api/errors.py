"""Errors as people read them: a 4xx with one ``detail`` sentence naming what is wrong."""

from __future__ import annotations

from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import IntegrityError

from app.core.errors import CoreError
from app.services.errors import Conflict, Forbidden, NotFound
from app.store import CorruptBlob
from app.telemetry import MalformedTelemetry

__all__ = ["Conflict", "NotFound", "install"]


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

    async def invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        """One sentence per problem, naming the field; the structured list stays in ``errors``."""
        problems = []
        for error in exc.errors():
            where = ".".join(str(part) for part in error["loc"] if part != "body") or "body"
            problems.append(f"{where}: {error['msg']}")
        return JSONResponse(
            {"detail": "; ".join(problems), "errors": jsonable_encoder(exc.errors())},
            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
        )

    app.add_exception_handler(RequestValidationError, invalid_request)

    async def integrity(request: Request, exc: IntegrityError) -> JSONResponse:
        return JSONResponse(
            {"detail": "that conflicts with a stored record (a name already in use?)"},
            status_code=status.HTTP_409_CONFLICT,
        )

    app.add_exception_handler(IntegrityError, integrity)
