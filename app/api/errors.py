"""Errors as people read them: a 4xx with one ``detail`` sentence naming what is wrong."""

from __future__ import annotations

import math
from collections.abc import Awaitable, Callable
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError, IntegrityError, InterfaceError, OperationalError

from app.core.errors import CoreError
from app.jobs.states import IllegalTransition
from app.services.errors import Busy, Conflict, Forbidden, NotFound
from app.store import CorruptBlob, StorageFull
from app.telemetry import MalformedTelemetry

__all__ = [
    "DATABASE_FULL", "DATABASE_UNAVAILABLE", "DEFAULT_STATUS_CODES", "MAX_REPORTED_ERRORS",
    "RETRY_AFTER_BY_ERROR", "RETRY_AFTER_S", "Conflict", "DatabaseError", "NotFound",
    "add_exception_handlers", "database_problem", "disk_full", "install", "outage",
    "reported_errors",
]  # fmt: skip

MAX_REPORTED_ERRORS = 10
"""Most validation problems one 422 lists; the rest are counted. The schemas bound how many
there can be (unknown fields are refused in one error past this many, lists have a
``max_length``), and the answer's size stays bounded whatever the body held."""
_MAX_ECHO = 200  # characters of a refused value, or of one part of a location, echoed back

RETRY_AFTER_S = "5"
DATABASE_UNAVAILABLE = "the database is unavailable (down, restarting or unreachable); retry later"
DATABASE_FULL = (
    "the database's disk is full (with SQLite, the data directory DRIFTNAV_DATA_DIR): free disk "
    "space there, then retry"
)


def disk_full(error: OperationalError) -> bool:
    """SQLite's SQLITE_FULL, PostgreSQL's disk_full (SQLSTATE 53100)."""
    orig = error.orig
    return getattr(orig, "sqlite_errorname", None) == "SQLITE_FULL" or (
        getattr(orig, "sqlstate", None) == "53100"
    )


DatabaseError = DBAPIError
"""Whatever the database refused: what a route that answers every database failure itself
catches (telemetry ingest answers them all 503, so a drifter resends)."""


def outage(error: DatabaseError) -> bool:
    """Whether the database is down or unreachable (or its disk full), not refusing this
    request for a fault of the server's."""
    return isinstance(error, OperationalError | InterfaceError)


def database_problem(error: DatabaseError) -> str:
    """What to tell a client about ``error``: the disk is full, or the database is away."""
    return (
        DATABASE_FULL
        if isinstance(error, OperationalError) and disk_full(error)
        else (DATABASE_UNAVAILABLE)
    )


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


def _short(value: Any) -> Any:
    """A location part or refused value small enough to echo: long text is cut, a large
    structure is described instead of repeated."""
    if isinstance(value, str):
        return value if len(value) <= _MAX_ECHO else value[:_MAX_ECHO] + "…"
    if isinstance(value, bool | int | float) or value is None:
        return value
    if hasattr(value, "__len__") and len(value) > _MAX_ECHO // 2:  # no repr of 50,000 keys
        return f"<{type(value).__name__} of {len(value):,} items>"
    text = repr(value)
    if len(text) <= _MAX_ECHO:
        return value
    size = f" of {len(value):,} items" if hasattr(value, "__len__") else ""
    return f"<{type(value).__name__}{size}>"


def reported_errors(errors: list[dict[str, Any]]) -> tuple[str, list[dict[str, Any]]]:
    """The ``detail`` sentence and the ``errors`` list of a validation 422: at most
    :data:`MAX_REPORTED_ERRORS` problems, refused values and location parts cut short."""
    shown = []
    for error in errors[:MAX_REPORTED_ERRORS]:
        error = {**error, "loc": tuple(_short(part) for part in error["loc"])}
        if "input" in error:
            error["input"] = _short(error["input"])
        error.pop("url", None)
        shown.append(error)
    problems = []
    for error in shown:
        where = ".".join(str(part) for part in error["loc"] if part != "body") or "body"
        joint = " " if error.get("type") == "number_range" else ": "  # "x must be …"
        problems.append(f"{where}{joint}{error['msg']}")
    if len(errors) > len(shown):
        problems.append(f"and {len(errors) - len(shown):,} more problems")
    return "; ".join(problems), _finite(jsonable_encoder(shown))


DEFAULT_STATUS_CODES: dict[type[Exception], int] = {
    NotFound: status.HTTP_404_NOT_FOUND,
    Conflict: status.HTTP_409_CONFLICT,
    IllegalTransition: status.HTTP_409_CONFLICT,
    Forbidden: status.HTTP_403_FORBIDDEN,
    Busy: status.HTTP_429_TOO_MANY_REQUESTS,
    MalformedTelemetry: status.HTTP_400_BAD_REQUEST,
    CoreError: status.HTTP_422_UNPROCESSABLE_CONTENT,
    CorruptBlob: status.HTTP_500_INTERNAL_SERVER_ERROR,
    StorageFull: status.HTTP_507_INSUFFICIENT_STORAGE,
}
"""Domain errors answered ``{"detail": str(error)}`` with this status; a subclass answers
as its nearest listed base."""

RETRY_AFTER_BY_ERROR: dict[type[Exception], str] = {Busy: "10"}
"""The ``Retry-After`` seconds some of them send: a full queue or solver frees up shortly."""


def exception_handler(
    status_code: int, retry_after: str | None = None
) -> Callable[[Request, Exception], Awaitable[JSONResponse]]:
    """A handler answering the error's message as ``detail`` with ``status_code``."""
    headers = None if retry_after is None else {"Retry-After": retry_after}

    async def handler(request: Request, exc: Exception) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status_code, headers=headers)

    return handler


def add_exception_handlers(
    app: FastAPI,
    status_codes: dict[type[Exception], int],
    retry_after: dict[type[Exception], str] = RETRY_AFTER_BY_ERROR,
) -> None:
    for error, status_code in status_codes.items():
        app.add_exception_handler(error, exception_handler(status_code, retry_after.get(error)))


async def database_down(request: Request, exc: Exception) -> JSONResponse:
    """The database server is down, refused the connection or dropped it mid-transaction
    (or SQLite stayed locked): a 503 with ``Retry-After``, not a 500; its disk full: 507."""
    if isinstance(exc, OperationalError) and disk_full(exc):
        return JSONResponse(
            {"detail": DATABASE_FULL}, status_code=status.HTTP_507_INSUFFICIENT_STORAGE
        )
    return JSONResponse(
        {"detail": DATABASE_UNAVAILABLE},
        status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
        headers={"Retry-After": RETRY_AFTER_S},
    )


async def invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
    """One sentence per problem, naming the field; the structured list stays in ``errors``
    (both cut at :data:`MAX_REPORTED_ERRORS`)."""
    detail, shown = reported_errors(list(exc.errors()))
    return JSONResponse(
        {"detail": detail, "errors": shown}, status_code=status.HTTP_422_UNPROCESSABLE_CONTENT
    )


async def integrity(request: Request, exc: IntegrityError) -> JSONResponse:
    """A 409 that never echoes the database's message (it quotes SQL and stored values)."""
    return JSONResponse(
        {"detail": "that conflicts with a stored record (a name already in use?)"},
        status_code=status.HTTP_409_CONFLICT,
    )


def install(app: FastAPI) -> None:
    """The table's handlers, and those that need more than a status code."""
    add_exception_handlers(app, DEFAULT_STATUS_CODES)
    app.add_exception_handler(OperationalError, database_down)
    app.add_exception_handler(InterfaceError, database_down)
    app.add_exception_handler(RequestValidationError, invalid_request)
    app.add_exception_handler(IntegrityError, integrity)
