"""The browser app: the built frontend (``frontend/dist``) served at ``/`` beside the API.

``/`` and every unknown path outside ``/api`` answer ``index.html`` (the app routes in the
browser), ``/assets/*`` are Vite's content-hashed files and are cached for a year, other files
at the top of the directory (``favicon.ico``) are served as they are. Unknown ``/api`` paths
keep the API's JSON 404. No route is added to the API's route table: this is the router's
fallback, reached only when no API route matched the path (a wrong method on an API path
stays a 405). Every page carries a content security policy that admits only this origin,
``data:``/``blob:`` images and the configured tile server; ``app.api.security`` adds it, with
the other security headers, to every response.
"""

from __future__ import annotations

import html
import re
from pathlib import Path
from urllib.parse import urlsplit

from starlette.exceptions import HTTPException
from starlette.responses import FileResponse, HTMLResponse, Response
from starlette.types import Receive, Scope, Send

__all__ = ["FrontendFallback", "content_security_policy", "tile_origin"]

INDEX_CACHE = "no-cache"
ASSET_CACHE = "public, max-age=31536000, immutable"
_HOST = re.compile(r"(\*\.)?[A-Za-z0-9-]+(\.[A-Za-z0-9-]+)*(:[0-9]{1,5})?")


def tile_origin(tile_url: str) -> str | None:
    """The CSP source of an XYZ tile URL template: ``https://{s}.tile.example.org/{z}/…``
    → ``https://*.tile.example.org``. None for an empty or same-origin (relative) URL, or one
    whose host cannot be written as a CSP source (never a header-breaking string)."""
    parts = urlsplit(tile_url.strip())
    if parts.scheme not in ("http", "https") or not parts.netloc:
        return None
    host = re.sub(r"^\{[^{}/]*\}\.", "*.", parts.netloc.rpartition("@")[2])
    if not _HOST.fullmatch(host):
        return None
    return f"{parts.scheme}://{host}"


def content_security_policy(tile_url: str) -> str:
    """Scripts, styles, fonts and connections from this origin only; images also from
    ``data:``, ``blob:`` and the tile server; no plugins, frames or foreign form targets.
    Inline ``style`` attributes are admitted (Leaflet and Geoman write them into markup they
    build); inline and foreign scripts are not."""
    images = " ".join(filter(None, ("'self' data: blob:", tile_origin(tile_url))))
    return "; ".join(
        (
            "default-src 'self'",
            "script-src 'self'",
            "style-src 'self' 'unsafe-inline'",
            f"img-src {images}",
            "font-src 'self' data:",
            "connect-src 'self'",
            "object-src 'none'",
            "base-uri 'self'",
            "form-action 'self'",
            "frame-ancestors 'none'",
        )
    )


NOT_BUILT = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>driftnav: frontend not built</title></head>
<body style="font-family: sans-serif; max-width: 40em; margin: 3em auto">
<h1>driftnav</h1>
<p>The browser app is not built: there is no <code>index.html</code> in
<code>{directory}</code>.</p>
<p>Build it with <code>make run</code> (it builds the frontend and serves it), or
<code>npm ci &amp;&amp; npm run build</code> in <code>frontend/</code>, or point
<code>DRIFTNAV_FRONTEND_DIR</code> at a built copy.</p>
<p>The API works without it: <a href="/api/v1/docs">/api/v1/docs</a>.</p>
</body></html>
"""


class FrontendFallback:
    """The router's default handler: the frontend for paths no API route matched."""

    def __init__(self, directory: Path, api_prefix: str = "/api") -> None:
        self.directory = Path(directory)
        self.api_prefix = api_prefix.rstrip("/")

    def _file(self, relative: str) -> Path | None:
        """The regular file at ``relative`` inside the directory, never one outside it."""
        root = self.directory.resolve()
        try:
            path = (root / relative).resolve()
            if root not in path.parents or not path.is_file():
                return None
        except (OSError, ValueError):  # NUL bytes, names too long, symlink loops
            return None
        return path

    def response(self, method: str, path: str) -> Response:
        if path == self.api_prefix or path.startswith(self.api_prefix + "/"):
            raise HTTPException(404)  # the API's JSON 404
        if method not in ("GET", "HEAD"):
            raise HTTPException(405, headers={"Allow": "GET, HEAD"})
        relative = path.lstrip("/")
        if relative.startswith("assets/"):
            asset = self._file(relative)
            if asset is None:  # a missing script must not be answered with HTML
                raise HTTPException(404)
            return FileResponse(asset, headers={"Cache-Control": ASSET_CACHE})
        found = self._file(relative) if relative and "/" not in relative else None
        if found is not None and found.name != "index.html":
            return FileResponse(found, headers={"Cache-Control": INDEX_CACHE})
        index = self._file("index.html")
        if index is None:
            page = NOT_BUILT.format(directory=html.escape(str(self.directory)))
            return HTMLResponse(page, status_code=503, headers={"Cache-Control": "no-store"})
        return FileResponse(index, media_type="text/html", headers={"Cache-Control": INDEX_CACHE})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":  # a websocket nobody routes
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1000})
            return
        response = self.response(scope["method"].upper(), scope["path"])
        await response(scope, receive, send)


def install(app, directory: Path) -> None:
    """Make the frontend the fallback of ``app``'s router (after every API route)."""
    app.router.default = FrontendFallback(directory)
