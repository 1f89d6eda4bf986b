"""Request dependencies: the app's :class:`~app.api.runtime.Runtime` and its parts as typed
aliases (``SettingsDep``, ``StoreDep``, ``DB`` …), a database session per request, and role
checks on bearer tokens. The only module besides ``app.api.app`` that touches ``app.state``."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app.api.live import Broker
from app.api.ratelimit import RateLimits
from app.api.runtime import Runtime
from app.db.models import ROLES, ApiToken, Drifter
from app.jobs.deriver import EventDeriver
from app.jobs.dispatcher import Dispatcher
from app.jobs.ingest import IngestWriter
from app.services.policyfiles import LRU
from app.services.tokens import (
    check_signature,
    drifter_by_name,
    drifter_by_secret,
    operator_by_secret,
)
from app.settings import Settings
from app.store import BlobStore

__all__ = [
    "DB",
    "Admin",
    "BrokerDep",
    "DeriverDep",
    "DispatcherDep",
    "FleetTracksDep",
    "IngestDep",
    "Planner",
    "PolicyUrlDep",
    "RawBody",
    "Reader",
    "RuntimeDep",
    "SessionDep",
    "SettingsDep",
    "StoreDep",
    "Viewer",
    "authenticate_device",
    "device_by_query_secret",
    "require",
    "runtime_of",
]

_bearer = HTTPBearer(
    auto_error=False, description="An operator token from `driftnav token create`."
)


async def runtime_of(request: Request) -> Runtime:
    """The running app's :class:`Runtime` (set by the lifespan, ``app.api.app``)."""
    return request.app.state.runtime


RuntimeDep = Annotated[Runtime, Depends(runtime_of)]
"""The accessors are coroutines: FastAPI runs them on the event loop, not in a worker thread."""


async def _settings(runtime: RuntimeDep) -> Settings:
    return runtime.settings


async def _store(runtime: RuntimeDep) -> BlobStore:
    return runtime.store


async def _dispatcher(runtime: RuntimeDep) -> Dispatcher:
    return runtime.dispatcher


async def _broker(runtime: RuntimeDep) -> Broker:
    return runtime.broker


async def _deriver(runtime: RuntimeDep) -> EventDeriver:
    return runtime.deriver


async def _ingest(runtime: RuntimeDep) -> IngestWriter:
    return runtime.ingest


async def _fleet_tracks(runtime: RuntimeDep) -> LRU:
    return runtime.fleet_tracks


async def _policy_url(request: Request, runtime: RuntimeDep) -> Callable[[int], str]:
    """The URL of a policy's file from its id: under the configured ``public_url``, else a
    path relative to the server. Never built from the request's Host header, which the
    client chooses."""
    base = runtime.settings.public_url.rstrip("/")
    url_path_for = request.app.url_path_for

    def policy_url(policy_id: int) -> str:
        return base + url_path_for("download_policy", policy_id=policy_id)

    return policy_url


SettingsDep = Annotated[Settings, Depends(_settings)]
StoreDep = Annotated[BlobStore, Depends(_store)]
DispatcherDep = Annotated[Dispatcher, Depends(_dispatcher)]
BrokerDep = Annotated[Broker, Depends(_broker)]
DeriverDep = Annotated[EventDeriver, Depends(_deriver)]
IngestDep = Annotated[IngestWriter, Depends(_ingest)]
FleetTracksDep = Annotated[LRU, Depends(_fleet_tracks)]
PolicyUrlDep = Annotated[Callable[[int], str], Depends(_policy_url)]


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.runtime.sessions() as session:
        yield session


SESSION_CONCURRENCY = 30
"""Requests holding a database session at once. Waiting for a slot holds no worker thread,
and the pool has more connections than this (``app.db.POOL_CONNECTIONS``), so requests can
never all hold connections while waiting for threads, nor threads wait for connections."""

# The session ends when the handler returns, before the response is streamed (file downloads).
DB = Annotated[Session, Depends(get_session, scope="function", max_concurrency=SESSION_CONCURRENCY)]
SessionDep = DB


def _limits(request: Request) -> RateLimits:
    return request.app.state.runtime.limits


def _address(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def _before_credentials(request: Request) -> None:
    """429 while this client address has spent its failed-authentication allowance."""
    _limits(request).before_credentials(_address(request))


def _refused(request: Request, message: str) -> HTTPException:
    """The 401 of a credential that did not authenticate, counted against its address."""
    _limits(request).failed_credentials(_address(request))
    return _unauthorized(message)


def _operator(request: Request, session: Session, secret: str) -> ApiToken | None:
    token = operator_by_secret(session=session, secret=secret)
    if token is not None:
        _limits(request).operator_request(token.id, token.name)
    return token


def _device(request: Request, drifter: Drifter) -> Drifter:
    _limits(request).device_request(drifter.id, drifter.name)
    return drifter


def require(role: str):
    """A dependency that admits tokens of ``role`` or a higher one (within the token's
    request rate, ``app.api.ratelimit``)."""
    needed = ROLES.index(role)

    def check(
        request: Request,
        session: DB,
        credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    ) -> ApiToken:
        if credentials is None:
            raise _unauthorized("missing bearer token: send 'Authorization: Bearer <token>'")
        _before_credentials(request)
        token = _operator(request, session, credentials.credentials)
        if token is None:
            raise _refused(request, "unknown or revoked token")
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


async def raw_body(request: Request) -> bytes:
    return await request.body()


RawBody = Annotated[bytes, Depends(raw_body)]


def device_by_query_secret(session: Session, request: Request, secret: str) -> Drifter:
    """The drifter whose secret is ``secret`` (the OsmAnd protocol's device id), rate-limited
    like any device credential."""
    _before_credentials(request)
    drifter = drifter_by_secret(session=session, secret=secret)
    if drifter is None:
        raise _refused(
            request, "unknown device id: set the client's device identifier to the drifter's secret"
        )
    return _device(request, drifter)


def authenticate_device(session: Session, request: Request, body: bytes) -> Drifter:
    """The drifter sending ``request``: by its bearer device secret, or by an HMAC signature
    (``X-Driftnav-Drifter`` name, ``X-Driftnav-Timestamp``, ``X-Driftnav-Signature``) of the
    timestamp, method, path with query, and body (``docs/telemetry-protocol.md``); within
    the drifter's request rate."""
    headers = request.headers
    if "x-driftnav-signature" in headers:
        _before_credentials(request)
        name = headers.get("x-driftnav-drifter", "")
        drifter = drifter_by_name(session=session, name=name)
        if drifter is None or drifter.token_hash is None:
            raise _refused(request, "unknown drifter in X-Driftnav-Drifter, or it has no secret")
        query = request.url.query
        problem = check_signature(
            drifter.token_hash, headers.get("x-driftnav-timestamp", ""),
            headers["x-driftnav-signature"], request.method,
            request.url.path + (f"?{query}" if query else ""), body, datetime.now(UTC),
        )  # fmt: skip
        if problem:
            raise _refused(request, problem)
        return _device(request, drifter)
    scheme, _, secret = headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not secret:
        raise _unauthorized("send the drifter's secret as 'Authorization: Bearer <secret>'")
    _before_credentials(request)
    drifter = drifter_by_secret(session=session, secret=secret.strip())
    if drifter is None:
        raise _refused(request, "unknown or replaced drifter secret")
    return _device(request, drifter)


@dataclass(frozen=True)
class Principal:
    """Who reads: an operator (viewer or above) or one drifter (its own data only)."""

    operator: ApiToken | None = None
    drifter: Drifter | None = None

    def may_read_drifter(self, drifter_id: int) -> bool:
        return self.operator is not None or self.drifter.id == drifter_id


def reader(
    request: Request,
    session: DB,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Principal:
    if credentials is None:
        raise _unauthorized("missing bearer token: send 'Authorization: Bearer <token>'")
    _before_credentials(request)
    token = _operator(request, session, credentials.credentials)
    if token is not None:
        return Principal(operator=token)
    drifter = drifter_by_secret(session=session, secret=credentials.credentials)
    if drifter is None:
        raise _refused(request, "unknown or revoked token")
    return Principal(drifter=_device(request, drifter))


Reader = Annotated[Principal, Depends(reader)]
