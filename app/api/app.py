"""The FastAPI application: routes under /api/v1, the database, the store and the dispatcher."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.routing import APIRoute

from app.api import errors, frontend, security
from app.api.limits import BodySizeLimit
from app.api.responses import document_errors
from app.api.routes import (
    config,
    drifters,
    health,
    missions,
    planner,
    policies,
    solves,
    telemetry,
    tokens,
)
from app.api.runtime import started
from app.settings import Settings

__all__ = ["API_PREFIX", "create_app", "server_options"]

API_PREFIX = "/api/v1"
UPLOAD_PATHS = ("/regions/kml", "/flow-files")
GRACEFUL_SHUTDOWN_S = 5

log = logging.getLogger("driftnav")


def _operation_id(route: APIRoute) -> str:
    """Operation ids are the handler names: stable, and readable in generated clients."""
    return route.name


def server_options(settings: Settings) -> dict:
    """uvicorn's options for ``driftnav serve``. ``X-Forwarded-For`` is believed only from
    ``trusted_proxies`` (empty by default): uvicorn's own default trusts 127.0.0.1, where any
    local client (or one reaching the port with no proxy in front) could then name any address
    and step around the failed-authentication limit."""
    proxies = settings.trusted_proxy_list
    return {
        "host": settings.host,
        "port": settings.port,
        "log_level": "info",
        "proxy_headers": bool(proxies),
        "forwarded_allow_ips": proxies or None,
        # On SIGTERM/SIGINT open connections (a dashboard's event stream never ends by
        # itself) get this long before the app shuts down and stops its worker pool.
        "timeout_graceful_shutdown": GRACEFUL_SHUTDOWN_S,
    }


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service. On start it migrates the database, seeds the demo into an empty one and
    starts the dispatcher (embedded workers, or Dask when a scheduler is configured)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        with started(settings) as runtime:
            app.state.runtime = runtime  # the only app state: deps.py reads it
            yield

    app = FastAPI(
        title="driftnav",
        version="1",
        summary="Reachability policies for motorized river drifters",
        lifespan=lifespan,
        generate_unique_id_function=_operation_id,
        openapi_url=f"{API_PREFIX}/openapi.json",
        docs_url=f"{API_PREFIX}/docs",
        redoc_url=None,
        # No 307 to the path with(out) a trailing slash: clients follow it with the same
        # method, so a DELETE meant for one name could land on another resource.
        redirect_slashes=False,
    )
    errors.install(app)
    routers = (health, config, missions, solves, policies, planner, drifters, telemetry, tokens)
    for module in routers:
        app.include_router(module.router, prefix=API_PREFIX)
    document_errors(app)
    frontend.install(app, settings.frontend_dir)
    app.add_middleware(
        BodySizeLimit,
        default=settings.max_body_bytes,
        uploads=settings.max_upload_bytes,
        upload_suffixes=UPLOAD_PATHS,
    )
    security.install(app, settings, api_prefix=API_PREFIX)  # outermost: headers, CORS, limits
    return app
