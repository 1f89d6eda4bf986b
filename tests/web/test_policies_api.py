"""Policies through the API: metadata, the v1 file with ETag / If-None-Match / Range /
If-Range, contours, preview PNGs, and a file corrupted on disk."""

import hashlib
import io

from PIL import Image

from app.core.policyfile import decode
from app.core.reach import DEFAULT_METHOD
from app.jobs.task import PREVIEW_LAYERS
from tests.support.webtools import create_channel_mission, wait_for_jobs

API = "/api/v1"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def solved_policy(client) -> tuple[dict, dict, dict]:
    """The channel mission solved once: (mission, its job, its policy metadata)."""
    mission = create_channel_mission(client)
    r = client.post(f"{API}/missions/{mission['id']}/solves", json={})
    assert r.status_code == 202, r.text
    (job,) = wait_for_jobs(client, [j["id"] for j in r.json()["jobs"]])
    assert job["status"] == "successful", job
    r = client.get(f"{API}/policies/{job['policy_id']}")
    assert r.status_code == 200, r.text
    return mission, job, r.json()


def test_policy_metadata_and_download(service):
    mission, job, policy = solved_policy(service.as_("planner"))
    client = service.as_("viewer")
    pid, sha, size = policy["id"], policy["sha256"], policy["size"]

    listed = client.get(f"{API}/missions/{mission['id']}/policies").json()
    assert listed == [policy]
    assert client.get(f"{API}/missions/999/policies").status_code == 404
    assert policy["mission_id"] == mission["id"] and policy["method"] == DEFAULT_METHOD
    assert (policy["window"], policy["path_choice"]) == ("all-day", "only")
    assert policy["inputs_hash"] == job["inputs_hash"]
    assert len(sha) == 64 and int(sha, 16) >= 0 and size > 100
    assert policy["url"].endswith(f"{API}/policies/{pid}/file")
    assert policy["feasibility"] and policy["timings"]
    preview = policy["preview"]
    (south, west), (north, east) = preview["bounds"]
    lons, lats = zip(*preview["corners"], strict=True)
    assert len(preview["corners"]) == 4
    assert (south, north, west, east) == (min(lats), max(lats), min(lons), max(lons))
    assert -121.53 < west < east < -121.51 and 38.23 < south < north < 38.25
    assert set(preview["scales"]) == set(PREVIEW_LAYERS)
    assert preview["scales"]["heading"] == [0.0, 360.0, "deg"]
    assert preview["scales"]["flow"][1] > 0.5  # the channel's 0.6 m/s current

    r = client.get(policy["url"])
    assert r.status_code == 200
    body = r.content
    assert r.headers["content-type"] == "application/vnd.driftnav.policy"
    assert r.headers["etag"] == f'"{sha}"'
    assert r.headers["accept-ranges"] == "bytes"
    assert hashlib.sha256(body).hexdigest() == sha and len(body) == size
    assert int(r.headers["content-length"]) == size
    data = decode(body)
    assert (data.meta.window, data.meta.path_choice, data.meta.mission) == (
        "all-day", "only", "channel",
    )  # fmt: skip
    grid = mission["grid"]
    assert (data.meta.grid.nx, data.meta.grid.ny) == (grid["nx"], grid["ny"])
    assert data.V_shore.shape == (grid["ny"], grid["nx"])

    # Conditional GET: the client's copy is current (strong, weak, in a list, any).
    for header in (f'"{sha}"', f'W/"{sha}"', f'"0123", "{sha}"', f'"x",W/"{sha}"', "*"):
        r = client.get(policy["url"], headers={"If-None-Match": header})
        assert r.status_code == 304, header
        assert r.content == b"" and r.headers["etag"] == f'"{sha}"'
    for header in (f'"{sha[:-1]}"', f"{sha}x", '""'):
        r = client.get(policy["url"], headers={"If-None-Match": header})
        assert r.status_code == 200 and r.content == body, header
    # A current copy wins over a range request.
    r = client.get(policy["url"], headers={"If-None-Match": f'"{sha}"', "Range": "bytes=0-9"})
    assert r.status_code == 304

    # Resuming a download on a flaky link.
    r = client.get(policy["url"], headers={"Range": "bytes=100-"})
    assert r.status_code == 206
    assert r.headers["content-range"] == f"bytes 100-{size - 1}/{size}"
    assert r.content == body[100:] and int(r.headers["content-length"]) == size - 100
    assert r.headers["etag"] == f'"{sha}"'
    head = client.get(policy["url"], headers={"Range": "bytes=0-99"})
    assert head.status_code == 206 and head.content == body[:100]
    assert head.content + r.content == body
    r = client.get(policy["url"], headers={"Range": "bytes=-7"})
    assert r.status_code == 206 and r.content == body[-7:]
    r = client.get(policy["url"], headers={"Range": f"bytes=10-{size + 500}"})
    assert r.status_code == 206 and r.content == body[10:]
    r = client.get(policy["url"], headers={"Range": "bytes=0-9, 20-29"})
    assert r.status_code == 206
    assert r.headers["content-type"].startswith("multipart/byteranges")
    assert body[:10] in r.content and body[20:30] in r.content

    # If-Range: resume only if the file is still the one the client started on.
    r = client.get(policy["url"], headers={"Range": "bytes=100-", "If-Range": f'"{sha}"'})
    assert r.status_code == 206 and r.content == body[100:]
    for stale in (f'"{"0" * 64}"', f'W/"{sha}"'):
        r = client.get(policy["url"], headers={"Range": "bytes=100-", "If-Range": stale})
        assert r.status_code == 200 and r.content == body, stale

    # Ranges that cannot be served.
    r = client.get(policy["url"], headers={"Range": f"bytes={size}-"})
    assert r.status_code == 416 and r.headers["content-range"] == f"bytes */{size}"
    # Malformed ones are refused outright (400), never answered with a part of the file.
    for header in ("bytes=abc", "pages=0-10", "bytes=50-10", "bytes", "bytes=-"):
        r = client.get(policy["url"], headers={"Range": header})
        assert r.status_code == 400 and body[:16] not in r.content, header

    assert client.get(f"{API}/policies/{pid + 1}/file").status_code == 404
    assert client.get(f"{API}/policies/{pid + 1}").status_code == 404
    service.client.headers.pop("Authorization")
    assert service.client.get(policy["url"]).status_code == 401


def test_contours_and_previews(service):
    mission, _, policy = solved_policy(service.as_("planner"))
    client = service.as_("viewer")
    base = f"{API}/policies/{policy['id']}"

    r = client.get(f"{base}/contours")
    assert r.status_code == 200 and r.headers["content-type"] == "application/geo+json"
    contours = r.json()
    assert contours["type"] == "FeatureCollection"
    roles = [f["properties"]["role"] for f in contours["features"]]
    assert {"danger", "target"} <= set(roles) <= {"danger", "target", "infeasible", "cut_off"}
    (south, west), (north, east) = policy["preview"]["bounds"]
    for feature in contours["features"]:
        assert feature["type"] == "Feature"
        coords = feature["geometry"]["coordinates"]  # [] when no cell fails (a feasible policy)
        while coords and isinstance(coords[0][0], list):
            coords = [c for part in coords for c in part]
        for lon, lat in coords:
            assert west - 1e-6 <= lon <= east + 1e-6 and south - 1e-6 <= lat <= north + 1e-6

    grid = mission["grid"]
    images = {}
    for layer in PREVIEW_LAYERS:
        r = client.get(f"{base}/previews/{layer}.png")
        assert r.status_code == 200, layer
        assert r.headers["content-type"] == "image/png"
        assert r.content.startswith(PNG_SIGNATURE)
        image = Image.open(io.BytesIO(r.content))
        assert image.size == (grid["nx"], grid["ny"]), layer
        assert image.mode == "RGBA"
        images[layer] = r.content
    assert len(set(images.values())) == len(PREVIEW_LAYERS)
    for layer in ("depth", "V_shore", "flow.png"):
        r = client.get(f"{base}/previews/{layer}.png")
        assert r.status_code == 404 and "v_shore" in r.json()["detail"], layer
    assert client.get(f"{API}/policies/999/previews/flow.png").status_code == 404
    assert client.get(f"{API}/policies/999/contours").status_code == 404

    # Artifacts lost from the data directory are reported, naming what is missing.
    store = service.client.app.state.runtime.store
    store.delete("previews", policy["sha256"], ".heading.png")
    store.delete("contours", policy["sha256"], ".geojson")
    r = client.get(f"{base}/previews/heading.png")
    assert r.status_code == 404 and "heading.png is missing" in r.json()["detail"], r.text
    r = client.get(f"{base}/contours")
    assert r.status_code == 404 and "contours" in r.json()["detail"], r.text
    assert client.get(f"{base}/previews/flow.png").status_code == 200


def test_corrupted_policy_file_is_refused_and_not_reused(service_factory):
    first = service_factory()
    mission, job, policy = solved_policy(first.as_("planner"))
    path = first.client.app.state.runtime.store.path("policies", policy["sha256"])
    good = path.read_bytes()
    first.stop()

    # A flipped byte in the middle, size unchanged (bit rot, or a tampered copy).
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 0xFF
    path.write_bytes(bytes(bad))

    # A new process has verified nothing yet.
    service = service_factory()
    client = service.as_("viewer")
    for headers in ({}, {"Range": "bytes=100-"}, {"If-None-Match": '"stale"'}):
        r = client.get(policy["url"], headers=headers)
        assert r.status_code == 500, (headers, r.status_code)
        assert "SHA-256" in r.json()["detail"] and str(policy["id"]) in r.json()["detail"]
        assert bytes(bad) not in r.content
    # A client whose copy is the good one is still told it is current.
    r = client.get(policy["url"], headers={"If-None-Match": f'"{policy["sha256"]}"'})
    assert r.status_code == 304

    # Solving the unchanged inputs again does not reuse the damaged file: it builds anew.
    client = service.as_("planner")
    r = client.post(f"{API}/missions/{mission['id']}/solves", json={})
    (again,) = r.json()["jobs"]
    assert not again["reused"] and again["inputs_hash"] == job["inputs_hash"]
    (again,) = wait_for_jobs(client, [again["id"]])
    assert again["status"] == "successful" and again["policy_id"] != policy["id"]
    fresh = client.get(f"{API}/policies/{again['policy_id']}").json()
    r = client.get(fresh["url"])
    assert r.status_code == 200 and hashlib.sha256(r.content).hexdigest() == fresh["sha256"]

    # A file missing from the data directory is reported as missing, not served.
    path.unlink()
    r = client.get(policy["url"])
    assert r.status_code == 404 and "missing" in r.json()["detail"]
