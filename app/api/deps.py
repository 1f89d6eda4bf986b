"""Request dependencies: a database session per request, and role checks on bearer tokens."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import ROLES, ApiToken, Drifter
from app.services.tokens import check_signature, hash_token

__all__ = [
    "DB",
    "Admin",
    "Planner",
    "RawBody",
    "Reader",
    "Viewer",
    "authenticate_device",
    "require",
]

_bearer = HTTPBearer(
    auto_error=False, description="An operator token from `driftnav token create`."
)


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.sessions() as session:
        yield session


SESSION_CONCURRENCY = 30
"""Requests holding a database session at once. Waiting for a slot holds no worker thread,
and the pool has more connections than this (``app.db.POOL_CONNECTIONS``), so requests can
never all hold connections while waiting for threads, nor threads wait for connections."""

# The session ends when the handler returns, before the response is streamed (file downloads).
DB = Annotated[Session, Depends(get_session, scope="function", max_concurrency=SESSION_CONCURRENCY)]


def require(role: str):
    """A dependency that admits tokens of ``role`` or a higher one."""
    needed = ROLES.index(role)

    def check(
        session: DB,
        credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    ) -> ApiToken:
        if credentials is None:
            raise HTTPException(
                status.HTTP_401_UNAUTHORIZED,
                "missing bearer token: send 'Authorization: Bearer <token>'",
                headers={"WWW-Authenticate": "Bearer"},
            )
        token = session.scalar(
            select(ApiToken).where(
                ApiToken.token_hash == hash_token(credentials.credentials),
                ApiToken.revoked_at.is_(None),
            )
        )
        if token is None:
            raise HTTPException(
                status.HTTP_401_UNAUTHORIZED,
                "unknown or revoked token",
                headers={"WWW-Authenticate": "Bearer"},
            )
        if ROLES.index(token.role) < needed:
            raise HTTPException(
                status.HTTP_403_FORBIDDEN,
                f"this needs the {role} role; token {token.name!r} has {token.role}",
            )
        return token

    return check


Viewer = Annotated[ApiToken, Depends(require("viewer"))]
Planner = Annotated[ApiToken, Depends(require("planner"))]
Admin = Annotated[ApiToken, Depends(require("admin"))]


def _unauthorized(message: str) -> HTTPException:
    return HTTPException(
        status.HTTP_401_UNAUTHORIZED, message, headers={"WWW-Authenticate": "Bearer"}
    )


def device_by_secret(session: Session, secret: str) -> Drifter | None:
    return session.scalar(select(Drifter).where(Drifter.token_hash == hash_token(secret)))


async def raw_body(request: Request) -> bytes:
    return await request.body()


RawBody = Annotated[bytes, Depends(raw_body)]


def authenticate_device(session: Session, request: Request, body: bytes) -> Drifter:
    """The drifter sending ``request``: by its bearer device secret, or by an HMAC signature
    (``X-Driftnav-Drifter`` name, ``X-Driftnav-Timestamp``, ``X-Driftnav-Signature``) of the
    timestamp, method, path with query, and body (``docs/telemetry-protocol.md``)."""
    headers = request.headers
    if "x-driftnav-signature" in headers:
        name = headers.get("x-driftnav-drifter", "")
        # Names are printable (NUL, which PostgreSQL text cannot hold, never reaches a query).
        drifter = (
            session.scalar(select(Drifter).where(Drifter.name == name))
            if name.isprintable()
            else None
        )
        if drifter is None or drifter.token_hash is None:
            raise _unauthorized("unknown drifter in X-Driftnav-Drifter, or it has no secret")
        query = request.url.query
        problem = check_signature(
            drifter.token_hash, headers.get("x-driftnav-timestamp", ""),
            headers["x-driftnav-signature"], request.method,
            request.url.path + (f"?{query}" if query else ""), body, datetime.now(UTC),
        )  # fmt: skip
        if problem:
            raise _unauthorized(problem)
        return drifter
    scheme, _, secret = headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not secret:
        raise _unauthorized("send the drifter's secret as 'Authorization: Bearer <secret>'")
    drifter = device_by_secret(session, secret.strip())
    if drifter is None:
        raise _unauthorized("unknown or replaced drifter secret")
    return drifter


@dataclass(frozen=True)
class Principal:
    """Who reads: an operator (viewer or above) or one drifter (its own data only)."""

    operator: ApiToken | None = None
    drifter: Drifter | None = None

    def may_read_drifter(self, drifter_id: int) -> bool:
        return self.operator is not None or self.drifter.id == drifter_id


def reader(
    session: DB, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> Principal:
    if credentials is None:
        raise _unauthorized("missing bearer token: send 'Authorization: Bearer <token>'")
    token = session.scalar(
        select(ApiToken).where(
            ApiToken.token_hash == hash_token(credentials.credentials),
            ApiToken.revoked_at.is_(None),
        )
    )
    if token is not None:
        return Principal(operator=token)
    drifter = device_by_secret(session, credentials.credentials)
    if drifter is None:
        raise _unauthorized("unknown or revoked token")
    return Principal(drifter=drifter)


Reader = Annotated[Principal, Depends(reader)]
