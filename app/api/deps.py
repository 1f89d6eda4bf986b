"""Request dependencies: a database session per request, and role checks on bearer tokens."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import ROLES, ApiToken
from app.services.tokens import hash_token

__all__ = ["DB", "Admin", "Planner", "Viewer", "require"]

_bearer = HTTPBearer(
    auto_error=False, description="An operator token from `driftnav token create`."
)


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.sessions() as session:
        yield session


DB = Annotated[Session, Depends(get_session)]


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
