"""Every operation but telemetry ingest and health answers a typed body: its success response's
JSON (or GeoJSON) schema is a named model, or a list of one, so the generated frontend types
say what each field is (issue 14 item 6). File downloads, images and the event stream answer
bytes, not JSON."""

from app.api.app import create_app
from app.settings import Settings

UNTYPED = {"health", "post_telemetry", "osmand_query", "osmand_post"}
"""Health answers two strings; ingest answers JSON or text per the body's format."""
BYTES = {"download_policy", "get_policy_preview", "stream_fleet"}
"""The policy file, a PNG overlay and the server-sent event stream."""
JSON_TYPES = ("application/json", "application/geo+json")


def _named(schema: dict) -> bool:
    if schema.get("type") == "array":
        schema = schema.get("items", {})
    return set(schema) == {"$ref"}


def success_bodies(operation: dict) -> dict[str, dict]:
    """The JSON schemas of an operation's 2xx answers, by status and media type."""
    out = {}
    for code, response in operation["responses"].items():
        if code.startswith("2"):
            for media, content in response.get("content", {}).items():
                if media in JSON_TYPES:
                    out[f"{code} {media}"] = content.get("schema", {})
    return out


def operations(tmp_path) -> list[dict]:
    schema = create_app(Settings(data_dir=tmp_path)).openapi()
    return [operation for item in schema["paths"].values() for operation in item.values()]


def test_every_operation_but_ingest_and_health_answers_a_named_model(tmp_path):
    untyped = {}
    for operation in operations(tmp_path):
        name = operation["operationId"]
        if name in UNTYPED | BYTES:
            continue
        bodies = success_bodies(operation)
        if not bodies and "204" in operation["responses"]:
            continue  # a delete: no body
        loose = {k: s for k, s in bodies.items() if not _named(s)}
        if loose or not bodies:
            untyped[name] = loose or "no JSON success body"
    assert untyped == {}


def test_geojson_routes_document_their_media_type(tmp_path):
    by_name = {op["operationId"]: op for op in operations(tmp_path)}
    for name in ("get_policy_contours", "export_drift_velocities"):
        assert "200 application/geo+json" in success_bodies(by_name[name])


def test_the_exempt_operations_exist(tmp_path):
    names = {op["operationId"] for op in operations(tmp_path)}
    assert UNTYPED | BYTES <= names
