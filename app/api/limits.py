"""Request body size limits, enforced while the body streams in (not only by Content-Length)."""

from __future__ import annotations

import json

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

__all__ = ["BodySizeLimit"]


def _message(limit: int) -> str:
    return f"request body is larger than the limit of {limit:,} bytes"


class _TooLarge(HTTPException):
    """An HTTPException, so the framework's body parsers pass it on unchanged as a 413."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, _message(limit))


class BodySizeLimit:
    """413 for bodies over ``default`` bytes, or ``uploads`` bytes for a POST to an upload
    path; 400 for a Content-Length that is not a number.

    Only POST gets the upload limit: a PUT to ``…/path-choices/flow-files`` (a path choice
    named like an upload path) is a JSON body like any other.
    """

    def __init__(
        self, app: ASGIApp, *, default: int, uploads: int, upload_suffixes: tuple[str, ...]
    ) -> None:
        self.app = app
        self.default = default
        self.uploads = uploads
        self.upload_suffixes = upload_suffixes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        upload = scope["method"] == "POST" and scope["path"].endswith(self.upload_suffixes)
        limit = self.uploads if upload else self.default
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and not declared.isdigit():
            shown = declared.decode("latin-1")
            await self._reply(send, 400, f"Content-Length must be a byte count, got {shown!r}")
            return
        if declared is not None and int(declared) > limit:
            await self._reply(send, 413, _message(limit))
            return
        seen = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise _TooLarge(limit)
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except _TooLarge:
            if not started:
                await self._reply(send, 413, _message(limit))

    @staticmethod
    async def _reply(send: Send, code: int, detail: str) -> None:
        body = json.dumps({"detail": detail}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": code,
                "headers": [(b"content-type", b"application/json")],
            }
        )
        await send({"type": "http.response.body", "body": body})
