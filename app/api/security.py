"""Response security headers, the CORS policy, rate limits and the access log's redaction:
the one place the service's HTTP hardening is installed (``docs/security.md``).

* Every HTTP response, API and browser app alike, carries ``X-Content-Type-Options: nosniff``,
  ``Referrer-Policy: no-referrer``, ``X-Frame-Options: DENY`` and a content security policy:
  the browser app's (``app.api.frontend.content_security_policy``) outside ``/api``,
  ``default-src 'none'; frame-ancestors 'none'`` for API responses (JSON, files, images are
  never rendered as documents), and only ``frame-ancestors 'none'`` for the interactive docs
  page, whose Swagger UI loads from a CDN with an inline script.
* API responses that set no ``Cache-Control`` get ``no-store``: they carry operators' and
  drifters' data. Routes that set their own keep it (the policy file's
  ``private, max-age=0, must-revalidate`` with its ``ETag``, so 304 and Range keep working).
* CORS: none unless ``cors_origins`` names origins; then exactly those, with the methods the
  API has, the request headers a browser client sends (``Authorization``, ``Content-Type``,
  ``If-None-Match``, ``Range``) and ``ETag``, ``Content-Range``, ``Retry-After`` exposed.
  No credentials mode: the API authenticates by bearer token, never by cookie.
* The ``uvicorn.access`` log shows query strings; the OsmAnd protocol sends the drifter's
  secret as ``?id=``, so secret-bearing parameters are written as ``[redacted]``.
"""

from __future__ import annotations

import json
import logging
import re

from fastapi import FastAPI
from starlette.datastructures import MutableHeaders
from starlette.middleware.cors import CORSMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.frontend import content_security_policy

__all__ = ["SECRET_QUERY_PARAMETERS", "RedactSecrets", "SecurityHeaders", "install"]

API_CSP = "default-src 'none'; frame-ancestors 'none'"
INTERNAL_ERROR = json.dumps(
    {
        "detail": "the server failed on this request (a fault, logged for the operator); retry "
        "later, and report it if it persists"
    }
).encode()
DOCS_CSP = "frame-ancestors 'none'"
CORS_METHODS = ("GET", "POST", "PUT", "PATCH", "DELETE")
CORS_REQUEST_HEADERS = ("Authorization", "Content-Type", "If-None-Match", "Range")
CORS_EXPOSED_HEADERS = ("ETag", "Content-Range", "Retry-After")

SECRET_QUERY_PARAMETERS = (
    "id", "deviceid", "device_id", "token", "secret", "access_token", "key", "signature",
)  # fmt: skip
"""Query parameters whose values never reach the access log: OsmAnd's ``id``/``deviceid``
is the drifter's secret; the others are names a client might put a credential under."""

_SECRET_IN_QUERY = re.compile(
    r"(?i)(?<=[?&;])(" + "|".join(SECRET_QUERY_PARAMETERS) + r")=[^&;#\s]*"
)


def redact_target(target: str) -> str:
    """``target`` (a path with query) with secret-bearing parameter values replaced."""
    if "?" not in target:
        return target
    return _SECRET_IN_QUERY.sub(lambda m: f"{m.group(1)}=[redacted]", target)


class RedactSecrets(logging.Filter):
    """Rewrites uvicorn's access-log records, whose arguments are (client, method, path with
    query, HTTP version, status)."""

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args
        if isinstance(args, tuple) and len(args) >= 3 and isinstance(args[2], str):
            record.args = (*args[:2], redact_target(args[2]), *args[3:])
        return True


_REDACT = RedactSecrets()


class SecurityHeaders:
    """Adds the security headers to every HTTP response (see the module's docstring)."""

    def __init__(self, app: ASGIApp, *, tile_url: str, api_prefix: str, docs_url: str) -> None:
        self.app = app
        self.api_prefix = api_prefix.rstrip("/")
        self.docs_url = docs_url
        self.frontend_csp = content_security_policy(tile_url)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope["path"]
        api = path == self.api_prefix or path.startswith(self.api_prefix + "/")
        csp = DOCS_CSP if path == self.docs_url else API_CSP if api else self.frontend_csp

        started = False

        async def with_headers(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                headers = MutableHeaders(scope=message)
                headers["X-Content-Type-Options"] = "nosniff"
                headers["Referrer-Policy"] = "no-referrer"
                headers["X-Frame-Options"] = "DENY"
                headers["Content-Security-Policy"] = csp
                if api and "cache-control" not in headers:
                    headers["Cache-Control"] = "no-store"
            await send(message)

        try:
            await self.app(scope, receive, with_headers)
        except Exception:
            # An exception no handler knows: answer the 500 here, inside this middleware, so
            # it carries the headers too (Starlette's last-resort answer is sent outside every
            # middleware), then let it propagate to be logged with its traceback.
            if not started:
                await with_headers(
                    {"type": "http.response.start", "status": 500, "headers": [
                        (b"content-type", b"application/json"),
                        (b"content-length", str(len(INTERNAL_ERROR)).encode()),
                    ]}
                )  # fmt: skip
                await send({"type": "http.response.body", "body": INTERNAL_ERROR})
            raise


def install(app: FastAPI, settings, *, api_prefix: str) -> None:
    """CORS (when configured) and the headers; call after every other
    middleware, so the headers and CORS answers cover their responses (a 413) too."""
    if settings.cors_origin_list:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origin_list,
            allow_methods=list(CORS_METHODS),
            allow_headers=list(CORS_REQUEST_HEADERS),
            expose_headers=list(CORS_EXPOSED_HEADERS),
            allow_credentials=False,
            max_age=600,
        )
    app.add_middleware(
        SecurityHeaders, tile_url=settings.tile_url, api_prefix=api_prefix, docs_url=app.docs_url
    )
    access = logging.getLogger("uvicorn.access")
    if _REDACT not in access.filters:
        access.addFilter(_REDACT)
