"""Request size limits: JSON bodies and uploads, declared or streamed, and what is left after."""

import json

import pytest
from sqlalchemy import select

from app.db.models import FlowFile, Mission
from tests.support.webtools import channel_spec, create_channel_mission, mission_body

API = "/api/v1"
BODY_LIMIT = 2048
UPLOAD_LIMIT = 8192
KML_NS = "http://www.opengis.net/kml/2.2"


@pytest.fixture
def limited(service_factory):
    return service_factory(max_body_bytes=BODY_LIMIT, max_upload_bytes=UPLOAD_LIMIT)


def padded(body: dict, size: int) -> bytes:
    """``body`` as JSON, padded with trailing whitespace (still valid JSON) to ``size`` bytes."""
    data = json.dumps(body).encode()
    assert len(data) <= size
    return data + b" " * (size - len(data))


def chunks(data: bytes, size: int = 500):
    """A generator body: httpx sends it chunked, without Content-Length."""
    for i in range(0, len(data), size):
        yield data[i : i + size]


def multipart(data: bytes, filename: str = "f.csv") -> tuple[bytes, dict[str, str]]:
    boundary = "driftnav-test-boundary"
    body = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="{filename}"\r\n'
        f"Content-Type: application/octet-stream\r\n\r\n"
    ).encode() + data + f"\r\n--{boundary}--\r\n".encode()  # fmt: skip
    return body, {"content-type": f"multipart/form-data; boundary={boundary}"}


def padded_kml(size: int) -> bytes:
    """A KML document without placemarks, padded by a comment to ``size`` bytes: past the
    size check it is refused by the KML reader, which shows the check let it through."""
    head = f'<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="{KML_NS}"><Document>'
    tail = "</Document></kml>\n"
    pad = size - len(head) - len(tail) - len("<!--  -->")
    return (head + "<!-- " + "x" * pad + " -->" + tail).encode()


def stored_blobs(service) -> list:
    return [p for p in (service.settings.data_dir / "blobs").rglob("*") if p.is_file()]


def assert_too_large(r, limit: int) -> None:
    assert r.status_code == 413, r.text
    assert f"limit of {limit:,} bytes" in r.json()["detail"]


def test_json_body_at_the_limit_passes_one_byte_more_is_413(limited):
    client = limited.as_("planner")
    spec = channel_spec()
    headers = {"content-type": "application/json"}
    exact = padded(mission_body(spec, name="exact"), BODY_LIMIT)
    r = client.post(f"{API}/missions", content=exact, headers=headers)
    assert r.status_code == 201, r.text
    over = padded(mission_body(spec, name="over"), BODY_LIMIT + 1)
    r = client.post(f"{API}/missions", content=over, headers=headers)
    assert r.request.headers["content-length"] == str(BODY_LIMIT + 1)
    assert_too_large(r, BODY_LIMIT)
    assert [m["name"] for m in client.get(f"{API}/missions").json()] == ["exact"]


def test_streamed_body_without_content_length_is_counted(limited):
    client = limited.as_("planner")
    spec = channel_spec()
    headers = {"content-type": "application/json"}
    over = padded(mission_body(spec, name="over"), 3 * BODY_LIMIT)
    r = client.post(f"{API}/missions", content=chunks(over), headers=headers)
    assert "content-length" not in r.request.headers
    assert r.request.headers["transfer-encoding"] == "chunked"
    assert_too_large(r, BODY_LIMIT)
    # A streamed body within the limit is read as usual.
    small = padded(mission_body(spec, name="small"), BODY_LIMIT)
    r = client.post(f"{API}/missions", content=chunks(small), headers=headers)
    assert r.status_code == 201, r.text
    with limited.client.app.state.runtime.sessions() as session:
        assert session.scalars(select(Mission.name)).all() == ["small"]


@pytest.mark.parametrize("declared", ["abc", "-5", "1e3", "12 34"])
def test_content_length_that_is_not_a_number_is_400(limited, declared):
    client = limited.as_("planner")
    r = client.post(
        f"{API}/missions",
        content=b"{}",
        headers={"content-type": "application/json", "content-length": declared},
    )
    assert r.request.headers["content-length"] == declared
    assert r.status_code == 400, r.text
    assert r.json()["detail"] == f"Content-Length must be a byte count, got {declared!r}"


def test_size_is_checked_before_auth(limited):
    limited.client.headers.pop("Authorization", None)
    r = limited.client.post(
        f"{API}/missions",
        content=b" " * (BODY_LIMIT + 1),
        headers={"content-type": "application/json"},
    )
    assert_too_large(r, BODY_LIMIT)


def test_names_like_upload_paths_do_not_get_the_upload_limit(limited):
    """A path choice or window named "flow-files" puts an upload suffix on a JSON route."""
    client = limited.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    choice = {"name": "flow-files", "shore": ["R1"], "center": ["C"]}
    assert client.post(f"{base}/path-choices", json=choice).status_code == 201
    body = padded(choice, 2 * BODY_LIMIT)
    headers = {"content-type": "application/json"}
    r = client.put(f"{base}/path-choices/flow-files", content=body, headers=headers)
    assert_too_large(r, BODY_LIMIT)
    r = client.put(f"{base}/windows/flow-files", content=chunks(body), headers=headers)
    assert_too_large(r, BODY_LIMIT)


def test_uploads_have_the_larger_limit(limited):
    client = limited.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    between = BODY_LIMIT * 2
    assert between < UPLOAD_LIMIT
    # Past the JSON limit but within the upload limit, the files reach their readers.
    r = client.post(f"{base}/regions/kml", files={"file": ("r.kml", padded_kml(between))})
    assert r.status_code == 422 and "no Placemark" in r.json()["detail"], r.text
    r = client.post(f"{base}/flow-files", files={"file": ("f.bin", b"\x00" * between)})
    assert r.status_code == 422 and "format=csv|netcdf" in r.json()["detail"], r.text


def test_uploads_over_the_limit_are_refused_and_leave_nothing(limited):
    client = limited.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    regions = client.get(f"{base}/regions").json()
    big_kml = padded_kml(UPLOAD_LIMIT + 1)
    big_csv = b"lon,lat,u,v\n" + b"-121.52,38.24,0.0,-0.4\n" * (UPLOAD_LIMIT // 20)
    assert len(big_csv) > UPLOAD_LIMIT
    for url, data in ((f"{base}/regions/kml", big_kml), (f"{base}/flow-files", big_csv)):
        r = client.post(url, files={"file": ("upload.csv", data)})
        assert int(r.request.headers["content-length"]) > UPLOAD_LIMIT
        assert_too_large(r, UPLOAD_LIMIT)
        body, headers = multipart(data)
        r = client.post(url, content=chunks(body, 1000), headers=headers)
        assert "content-length" not in r.request.headers
        assert_too_large(r, UPLOAD_LIMIT)
    assert client.get(f"{base}/regions").json() == regions
    assert client.get(f"{base}/flow-files").json() == []
    with limited.client.app.state.runtime.sessions() as session:
        assert session.scalars(select(FlowFile)).all() == []
    assert stored_blobs(limited) == []
