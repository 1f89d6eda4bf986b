"""The OpenAPI contract: every route has a stable, unique operation id (generated clients
and the planner depend on them), and the schema itself is valid JSON Schema for clients."""

import json
from pathlib import Path

from app.api.app import API_PREFIX, create_app
from app.cli import main, openapi_json
from app.settings import Settings

SNAPSHOT = Path(__file__).resolve().parents[2] / "frontend" / "openapi.json"

OPERATIONS = {
    ("GET", "/health"): "health",
    ("GET", "/config"): "get_config",
    ("GET", "/missions"): "list_missions",
    ("POST", "/missions"): "create_mission",
    ("GET", "/missions/{mission_id}"): "get_mission_by_id",
    ("PATCH", "/missions/{mission_id}"): "update_mission",
    ("DELETE", "/missions/{mission_id}"): "delete_mission",
    ("GET", "/missions/{mission_id}/regions"): "get_regions",
    ("PUT", "/missions/{mission_id}/regions"): "put_regions",
    ("POST", "/missions/{mission_id}/regions/kml"): "import_regions_kml",
    ("GET", "/missions/{mission_id}/path-choices"): "list_path_choices",
    ("POST", "/missions/{mission_id}/path-choices"): "create_path_choice",
    ("PUT", "/missions/{mission_id}/path-choices/{name}"): "update_path_choice",
    ("DELETE", "/missions/{mission_id}/path-choices/{name}"): "delete_path_choice",
    ("GET", "/missions/{mission_id}/flow-files"): "list_flow_files",
    ("POST", "/missions/{mission_id}/flow-files"): "upload_flow_file",
    ("GET", "/missions/{mission_id}/windows"): "list_windows",
    ("POST", "/missions/{mission_id}/windows"): "create_window",
    ("PUT", "/missions/{mission_id}/windows/{name}"): "update_window",
    ("DELETE", "/missions/{mission_id}/windows/{name}"): "delete_window",
    ("POST", "/missions/{mission_id}/solves"): "enqueue_mission_solves",
    ("GET", "/jobs"): "list_jobs",
    ("GET", "/jobs/{job_id}"): "get_job",
    ("POST", "/jobs/{job_id}/cancel"): "cancel_job",
    ("POST", "/jobs/{job_id}/retry"): "retry_job",
    ("GET", "/missions/{mission_id}/policies"): "list_policies",
    ("GET", "/policies/{policy_id}"): "get_policy",
    ("GET", "/policies/{policy_id}/file"): "download_policy",
    ("GET", "/policies/{policy_id}/contours"): "get_policy_contours",
    ("GET", "/policies/{policy_id}/previews/{layer}.png"): "get_policy_preview",
    ("GET", "/missions/{mission_id}/windows/{name}/flow"): "get_window_flow",
    ("GET", "/policies/{policy_id}/sample"): "sample_policy",
    ("GET", "/policies/{policy_id}/feasibility"): "get_policy_feasibility",
    ("POST", "/missions/{mission_id}/simulations"): "run_fleet_simulation",
    ("GET", "/missions/{mission_id}/publication-check"): "get_publication_check",
    ("POST", "/missions/{mission_id}/publish"): "publish_mission",
    ("GET", "/missions/{mission_id}/publications"): "list_publications",
    ("GET", "/drifters"): "list_drifters",
    ("POST", "/drifters"): "register_drifter",
    ("POST", "/drifters/{drifter_id}/token"): "rotate_drifter_token",
    ("GET", "/drifters/{drifter_id}"): "get_drifter",
    ("PATCH", "/drifters/{drifter_id}"): "assign_drifter",
    ("DELETE", "/drifters/{drifter_id}"): "delete_drifter",
    ("GET", "/drifters/{drifter_id}/manifest"): "get_drifter_manifest",
    ("POST", "/telemetry"): "post_telemetry",
    ("GET", "/telemetry/osmand"): "osmand_query",
    ("POST", "/telemetry/osmand"): "osmand_post",
    ("GET", "/drifters/{drifter_id}/fixes"): "list_drifter_fixes",
    ("GET", "/drifters/{drifter_id}/segments"): "list_drifter_segments",
    ("GET", "/drifters/{drifter_id}/velocities.{extension}"): "export_drift_velocities",
    ("GET", "/events"): "list_events",
    ("POST", "/events/{event_id}/acknowledge"): "acknowledge_event",
    ("GET", "/fleet"): "get_fleet_summary",
    ("GET", "/stream"): "stream_fleet",
    ("GET", "/tokens"): "list_tokens",
    ("POST", "/tokens"): "create_api_token",
    ("DELETE", "/tokens/{token_id}"): "revoke_token",
}


def test_operation_ids_are_stable_and_unique(tmp_path):
    schema = create_app(Settings(data_dir=tmp_path)).openapi()
    found = {
        (method.upper(), path.removeprefix(API_PREFIX)): op["operationId"]
        for path, item in schema["paths"].items()
        for method, op in item.items()
    }
    assert found == OPERATIONS
    assert len(set(found.values())) == len(found)


def test_every_route_but_health_documents_bearer_auth(tmp_path):
    schema = create_app(Settings(data_dir=tmp_path)).openapi()
    for path, item in schema["paths"].items():
        for method, op in item.items():
            public = path.endswith(("/health", "/config"))
            if public or "/telemetry" in path:  # drifters sign their own
                assert "security" not in op
            else:
                assert op.get("security") == [{"HTTPBearer": []}], (method, path)


def test_the_committed_snapshot_is_the_live_schema():
    """The frontend's typed client is generated from frontend/openapi.json."""
    assert SNAPSHOT.is_file(), "run `driftnav openapi --output frontend/openapi.json`"
    committed = json.loads(SNAPSHOT.read_text(encoding="utf-8"))
    live = json.loads(openapi_json())
    assert committed == live, "run `driftnav openapi --output frontend/openapi.json`"
    assert SNAPSHOT.read_text(encoding="utf-8") == openapi_json(), (
        "frontend/openapi.json is not formatted as the command writes it: "
        "run `driftnav openapi --output frontend/openapi.json`"
    )


def test_openapi_command_prints_or_writes_sorted_indented_json(tmp_path, capsys):
    assert main(["openapi"]) == 0
    printed = capsys.readouterr().out
    schema = json.loads(printed)
    assert schema["info"]["title"] == "driftnav"
    assert printed == json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"
    out = tmp_path / "openapi.json"
    assert main(["openapi", "--output", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == printed
