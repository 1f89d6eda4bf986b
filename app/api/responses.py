"""The error responses each operation documents in the OpenAPI schema.

Every error is ``{"detail": "<one sentence>"}`` (a request validation error adds the structured
``errors`` list, ``app.api.errors``), and which ones an operation can answer follows from what
it has: a token (401 missing or unknown, 403 role too low or another drifter's data, 429 over its
rate), path parameters or a record named in the query or body (404 unknown id or name), a body (413 too large, 400 when it cannot be
parsed at all; the telemetry routes also for a body that cannot be decoded), parameters or a body (422), a write (409 conflict with a stored record,
507 disk full) and the database (503 unavailable). :func:`document_errors` adds them to the
schema the app generates (FastAPI's documented way to extend it: replacing ``app.openapi``), so
the schema lists what the handlers really answer; ``tests/fuzz/test_api_schema.py`` checks every
response against it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from fastapi import FastAPI
from fastapi.responses import JSONResponse

from app.api.schemas import Problem, ValidationProblem

__all__ = ["DEVICE_INGEST", "GeoJSONResponse", "document_errors", "error_codes"]


class GeoJSONResponse(JSONResponse):
    """JSON answered as ``application/geo+json`` (RFC 7946). As a route's ``response_class``
    with a ``response_model`` it documents that model under this media type; a route that
    serves stored GeoJSON bytes returns its own ``Response`` and is documented the same way."""

    media_type = "application/geo+json"


DEVICE_INGEST = frozenset({"post_telemetry", "osmand_query", "osmand_post"})
"""Operations that authenticate a drifter inside the handler (bearer secret, signature or
device id), so the schema shows no security requirement for them."""
REFERENCES_IN_BODY = frozenset({"register_drifter"})
"""Operations without path parameters whose body names a record (a mission, a path choice)."""
UNCHECKED = frozenset({"osmand_query", "osmand_post"})
"""Operations whose parameters the handler reads as sent (FastAPI validates none: no 422)."""
WITHOUT_DATABASE = frozenset({"get_config"})

_WRITES = {"post", "put", "patch", "delete"}
_DESCRIPTIONS = {
    400: "The body cannot be parsed (not UTF-8 JSON, or a telemetry body that cannot be "
    "decoded as a whole); ``detail`` says what to change.",
    401: "Missing, unknown or revoked token (or drifter secret, or a bad signature).",
    403: "The token's role is too low, or a drifter asks for another drifter's data.",
    404: "No record with that id or name.",
    409: "Conflicts with a stored record: a name in use, a record still referenced, a state.",
    413: "The request body is over the size limit.",
    422: "A parameter or the body is invalid; ``detail`` names the field.",
    429: "Over a rate or concurrency limit; retry after ``Retry-After`` seconds.",
    503: "The database is unavailable; retry after ``Retry-After`` seconds.",
    507: "The disk of the database or of the policy store is full.",
}
_REF = "#/components/schemas/{model}"


def error_codes(method: str, operation: dict[str, Any]) -> set[int]:
    """The error statuses of one OpenAPI ``operation`` (``method`` lower case)."""
    parameters = operation.get("parameters", [])
    device = operation.get("operationId") in DEVICE_INGEST
    codes = set()
    if operation.get("security") or device:
        codes |= {401, 403, 429}
    if operation.get("operationId") in REFERENCES_IN_BODY or any(
        p.get("in") == "path" or (p.get("in") == "query" and p.get("name", "").endswith("_id"))
        for p in parameters
    ):
        codes.add(404)
    if "requestBody" in operation or (device and method == "post"):
        codes |= {400, 413}
    if device:
        codes.add(400)
    if (parameters or "requestBody" in operation) and operation.get("operationId") not in UNCHECKED:
        codes.add(422)
    if method in _WRITES:
        codes |= {409, 507}
    if operation.get("operationId") not in WITHOUT_DATABASE:
        codes.add(503)
    return codes


def _add_errors(schema: dict[str, Any]) -> None:
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for model in (Problem, ValidationProblem):
        definition = model.model_json_schema(ref_template=_REF)
        components.update(definition.pop("$defs", {}))
        components[model.__name__] = definition
    for path in schema.get("paths", {}).values():
        for method, operation in path.items():
            responses = operation.setdefault("responses", {})
            for code in sorted(error_codes(method, operation)):
                model = ValidationProblem if code == 422 else Problem
                content = {
                    "application/json": {"schema": {"$ref": _REF.format(model=model.__name__)}}
                }
                documented = responses.get(str(code), {})
                if code == 422:  # FastAPI's default 422 describes its own error body, not ours
                    documented = {}
                responses[str(code)] = {
                    "description": documented.get("description", _DESCRIPTIONS[code]),
                    "content": content,
                }
    text = json.dumps(schema)
    for name in ("HTTPValidationError", "ValidationError"):  # FastAPI's, no longer referenced
        if name in components and json.dumps(_REF.format(model=name)) not in text:
            del components[name]


def document_errors(app: FastAPI) -> None:
    """Make ``app``'s OpenAPI schema list each operation's error responses."""
    generate: Callable[[], dict[str, Any]] = app.openapi
    done: list[dict[str, Any]] = []

    def openapi() -> dict[str, Any]:
        schema = generate()  # FastAPI's, cached until the routes change
        if not done or done[0] is not schema:
            _add_errors(schema)
            done[:] = [schema]
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
