"""Uploads: regions as KML/KMZ, current files (CSV, NetCDF) and the windows and solves using
them; hostile and malformed files are refused with a reason and leave nothing behind."""

import copy
import hashlib
import io
import zipfile
from xml.sax.saxutils import escape

import numpy as np
import pytest
import shapely
from pyproj import Transformer
from shapely.geometry import shape
from sqlalchemy import func, select

from app.db.models import FlowFile, Job, Region
from tests.support.missions import ORIGIN
from tests.support.webtools import channel_spec, create_channel_mission, wait_for_jobs

API = "/api/v1"
KML_NS = "http://www.opengis.net/kml/2.2"
_TO_LONLAT = Transformer.from_crs(32610, 4326, always_xy=True)  # the channel's UTM zone
PLACEMARK = (
    "<Placemark><name>C</name><Polygon><outerBoundaryIs><LinearRing><coordinates>"
    "-121.52,38.24 -121.519,38.24 -121.519,38.241 -121.52,38.24"
    "</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
)


# -- KML ----------------------------------------------------------------------------------


def _ring(positions) -> str:
    coordinates = " ".join(f"{lon:.10f},{lat:.10f},0" for lon, lat in positions)
    return f"<LinearRing><coordinates>{coordinates}</coordinates></LinearRing>"


def _polygon(rings) -> str:
    outer, *holes = rings
    inner = "".join(f"<innerBoundaryIs>{_ring(h)}</innerBoundaryIs>" for h in holes)
    return f"<Polygon><outerBoundaryIs>{_ring(outer)}</outerBoundaryIs>{inner}</Polygon>"


def kml_document(collection: dict) -> bytes:
    """A KML 2.2 document with one named Placemark per labelled GeoJSON (Multi)Polygon."""
    placemarks = []
    for feature in collection["features"]:
        geometry = feature["geometry"]
        if geometry["type"] == "Polygon":
            shapes = _polygon(geometry["coordinates"])
        else:
            polygons = "".join(_polygon(p) for p in geometry["coordinates"])
            shapes = f"<MultiGeometry>{polygons}</MultiGeometry>"
        name = escape(feature["properties"]["label"])
        placemarks.append(f"<Placemark><name>{name}</name>{shapes}</Placemark>")
    return (
        f'<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="{KML_NS}"><Document>'
        + "".join(placemarks)
        + "</Document></kml>\n"
    ).encode()


def shifted(feature: dict, label: str, dlon: float) -> dict:
    moved = copy.deepcopy(feature)
    moved["properties"] = {"label": label}
    moved["geometry"] = shapely.geometry.mapping(
        shapely.transform(shape(feature["geometry"]), lambda xy: xy + np.array([dlon, 0.0]))
    )
    return moved


def same_shape(a: dict, b: dict) -> bool:
    """Equal polygons up to ring orientation and start vertex (KML import rewinds rings)."""
    return shape(a).normalize().equals_exact(shape(b).normalize(), tolerance=1e-9)


def regions_now(service, mission_id: int) -> tuple[dict, int]:
    """The regions through the API, and the number of region rows in the database."""
    collection = service.client.get(f"{API}/missions/{mission_id}/regions").json()
    with service.client.app.state.runtime.sessions() as session:
        rows = session.scalar(select(func.count()).select_from(Region))
    return collection, rows


def test_kml_import_replaces_the_regions(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    r1, c = channel_spec()["mission"]["regions"]["features"]
    # R1 as drawn, C moved ~4 m east, and a new strip R2 ~26 m east of the centre line.
    wanted = [r1, shifted(c, "C", 5e-5), shifted(c, "R2", 3e-4)]
    kml = kml_document({"type": "FeatureCollection", "features": wanted})
    r = client.post(f"{base}/regions/kml", files={"file": ("regions.kml", kml)})
    assert r.status_code == 200, r.text
    collection, rows = regions_now(service, mission["id"])
    assert r.json() == collection
    assert [f["properties"] for f in collection["features"]] == [
        {"label": "R1"}, {"label": "C"}, {"label": "R2"}
    ]  # fmt: skip
    for got, want in zip(collection["features"], wanted, strict=True):
        assert same_shape(got["geometry"], want["geometry"]), want["properties"]
    assert not same_shape(collection["features"][1]["geometry"], c["geometry"])
    assert rows == 3
    # The same regions as a KMZ archive (doc.kml inside a zip) replace them again.
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("doc.kml", kml_document({"type": "FeatureCollection", "features": [r1, c]}))
    r = client.post(f"{base}/regions/kml", files={"file": ("regions.kmz", archive.getvalue())})
    assert r.status_code == 200, r.text
    collection, rows = regions_now(service, mission["id"])
    assert [f["properties"]["label"] for f in collection["features"]] == ["R1", "C"]
    assert same_shape(collection["features"][1]["geometry"], c["geometry"]) and rows == 2


def _kmz(name: str, data: bytes) -> bytes:
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(name, data)
    return archive.getvalue()


def hostile_kml() -> dict[str, tuple[bytes, str]]:
    """Upload → a phrase its 422 must contain."""
    kml = f'<kml xmlns="{KML_NS}"><Document>{{}}</Document></kml>'
    laughs = "".join(
        f'<!ENTITY lol{i} "{f"&lol{i - 1};" * 10}">' for i in range(1, 10)
    )  # fmt: skip
    billion = f'<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY lol0 "lol">{laughs}]>' + kml.format(
        PLACEMARK.replace("<name>C</name>", "<name>&lol9;</name>")
    )
    external = (
        '<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>'
        + kml.format(PLACEMARK.replace("<name>C</name>", "<name>&xxe;</name>"))
    )
    remote_dtd = '<?xml version="1.0"?><!DOCTYPE kml SYSTEM "http://127.0.0.1:9/k.dtd">' + (
        kml.format(PLACEMARK)
    )
    point = kml.format(
        "<Placemark><name>P1</name><Point><coordinates>-121.52,38.24</coordinates></Point>"
        "</Placemark>"
    )
    return {
        "billion laughs": (billion.encode(), "DTD"),
        "external entity": (external.encode(), "DTD"),
        "external DTD": (remote_dtd.encode(), "DTD"),
        "not XML": (b"\x89PNG\r\n\x1a\n not a kml", "not well-formed XML"),
        "not KML": (b"<gpx><trk/></gpx>", "not KML"),
        "empty": (b"", "not well-formed XML"),
        "no placemark": (kml.format("").encode(), "no Placemark"),
        "a point": (point.encode(), "P1"),
        "zip bomb": (_kmz("doc.kml", b" " * (9 * 2**20)), "8,388,608"),
        "zip without kml": (_kmz("notes.txt", b"hello"), "no .kml document"),
        "damaged zip": (b"PK\x03\x04" + b"\x00" * 40, "KMZ archive"),
    }


def test_hostile_and_malformed_kml_are_refused_unchanged(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    before = regions_now(service, mission["id"])
    for case, (data, phrase) in hostile_kml().items():
        r = client.post(f"{base}/regions/kml", files={"file": ("r.kml", data)})
        assert r.status_code == 422, (case, r.text)
        assert phrase in r.json()["detail"], (case, r.text)
        assert "root:" not in r.text and "lollol" not in r.text
        assert regions_now(service, mission["id"]) == before, case


def test_kml_that_breaks_the_mission_is_refused_unchanged(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    before = regions_now(service, mission["id"])
    r1, c = channel_spec()["mission"]["regions"]["features"]
    cases = [
        ([r1], 409, "'only'"),  # path choice 'only' uses C
        ([r1, c, shifted(c, "FAR", 0.05)], 422, "outside the water"),
        ([r1, c, shifted(c, "C", 1e-4)], 422, "C"),  # a label twice
    ]
    for features, code, phrase in cases:
        kml = kml_document({"type": "FeatureCollection", "features": features})
        r = client.post(f"{base}/regions/kml", files={"file": ("r.kml", kml)})
        assert r.status_code == code, (phrase, r.text)
        assert phrase in r.json()["detail"]
        assert regions_now(service, mission["id"]) == before


def test_kml_over_the_readers_limit_is_refused(service):
    """Within the service's upload limit (64 MiB) a KML document still may not exceed the
    KML reader's own 8 MiB bound, which keeps XML parsing cheap."""
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    r1, c = channel_spec()["mission"]["regions"]["features"]
    kml = kml_document({"type": "FeatureCollection", "features": [r1, c]})
    big = kml.replace(b"<Document>", b"<Document><!--" + b" " * (8 * 2**20) + b"-->")
    assert service.settings.max_upload_bytes > len(big) > 8 * 2**20
    r = client.post(f"{base}/regions/kml", files={"file": ("r.kml", big)})
    assert r.status_code == 422 and "at most 8,388,608" in r.json()["detail"], r.text


# -- flow files ---------------------------------------------------------------------------


def channel_csv(v: float = -0.4, *, y_max: float = 1020.0) -> bytes:
    """Uniform current (0, v) m/s at points every 20 m over the channel's reach and beyond,
    up to local y = ``y_max`` m (the water spans y = 0…1000 m, x = −60…60 m)."""
    x, y = np.meshgrid(np.arange(-220.0, 221.0, 20.0), np.arange(-20.0, y_max + 1, 20.0))
    lon, lat = _TO_LONLAT.transform(x.ravel() + ORIGIN[0], y.ravel() + ORIGIN[1])
    rows = [f"{a:.8f},{b:.8f},0.0,{v}" for a, b in zip(lon, lat, strict=True)]
    return ("lon,lat,u,v\n" + "\n".join(rows) + "\n").encode()


def stored_flows(service) -> tuple[list, list]:
    """Flow file rows, and the files under the data directory's blob store."""
    with service.client.app.state.runtime.sessions() as session:
        rows = session.scalars(select(FlowFile)).all()
    blobs = service.settings.data_dir / "blobs"
    return rows, sorted(p.name for p in blobs.rglob("*") if p.is_file())


def test_flow_file_upload_dedup_window_and_solve(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    data = channel_csv()
    r = client.post(f"{base}/flow-files", files={"file": ("flow.csv", data)})
    assert r.status_code == 201, r.text
    flow = r.json()
    sha = hashlib.sha256(data).hexdigest()
    assert (flow["sha256"], flow["size"], flow["format"]) == (sha, len(data), "csv")
    assert flow["filename"] == "flow.csv"
    assert (service.settings.data_dir / "blobs" / "flows" / sha).read_bytes() == data
    # The same bytes again, under another name: the stored row, not a second one.
    r = client.post(f"{base}/flow-files", files={"file": ("again.csv", data)})
    assert r.status_code == 200, r.text
    assert r.json() == flow
    assert client.get(f"{base}/flow-files").json() == [flow]
    # A tidal window reading it, and a solve of that window.
    window = {
        "name": "from-file",
        "validity": {"kind": "time_of_day", "start": 0.0, "end": 0.0},
        "flow": {"kind": "file", "flow_file_id": flow["id"]},
    }
    r = client.post(f"{base}/windows", json=window)
    assert r.status_code == 201, r.text
    assert r.json()["flow"]["flow_file_id"] == flow["id"]
    r = client.post(f"{base}/solves", json={"windows": ["from-file"]})
    assert r.status_code == 202, r.text
    (job,) = wait_for_jobs(client, [j["id"] for j in r.json()["jobs"]])
    assert job["status"] == "successful", job["error"]
    assert job["window"] == "from-file" and job["policy_id"] is not None
    policy = client.get(f"{API}/policies/{job['policy_id']}").json()
    assert policy["window"] == "from-file"
    with service.client.app.state.runtime.sessions() as session:
        spec = session.get(Job, job["id"]).spec
    assert spec["window"]["flow"] == {"kind": "file", "format": "csv", "sha256": sha,
                                      "time": None, "filename": "flow.csv"}  # fmt: skip


def test_format_comes_from_the_form_or_the_name(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    data = channel_csv()
    r = client.post(f"{base}/flow-files", files={"file": ("currents.txt", data)})
    assert r.status_code == 422 and "pass format=csv|netcdf" in r.json()["detail"]
    r = client.post(
        f"{base}/flow-files", files={"file": ("currents.txt", data)}, data={"format": "csv"}
    )
    assert r.status_code == 201 and r.json()["format"] == "csv", r.text


def bad_flow_uploads() -> dict[str, tuple[dict, str]]:
    """Case → (request parts, a phrase its 422 detail must contain)."""
    header = b"lon,lat,u,v\n"
    point = b"-121.52,38.24,"
    return {
        "south half only": ({"files": {"file": ("f.csv", channel_csv(y_max=480.0))}},
                            "must cover all the water"),
        "garbage": ({"files": {"file": ("gauge-7.csv", b"\x00\xff\xfe\x01garbage")}},
                    "'gauge-7.csv' is not UTF-8"),
        "classic NetCDF signature, junk": (
            {"files": {"file": ("schism-out.nc", b"CDF\x01" + b"junk" * 20)}},
            "'schism-out.nc'"),
        "HDF5 signature, junk": (
            {"files": {"file": ("f.nc", b"\x89HDF\r\n\x1a\n" + b"junk" * 20)}}, "NetCDF"),
        "unknown format": ({"files": {"file": ("f.csv", channel_csv())},
                            "data": {"format": "grib"}}, "('csv', 'netcdf')"),
        "CSV declared NetCDF": ({"files": {"file": ("f.csv", channel_csv())},
                                 "data": {"format": "netcdf"}}, "not NetCDF"),
        "empty": ({"files": {"file": ("f.csv", b"")}}, "empty"),
        "header only": ({"files": {"file": ("f.csv", header)}}, "0 sample point"),
        "wrong columns": ({"files": {"file": ("f.csv", b"a,b,c\n1,2,3\n")}}, "lon"),
        "not a number": ({"files": {"file": ("f.csv", header + point + b"x,1\n")}}, "line 2"),
        "absurd speed": ({"files": {"file": ("f.csv", channel_csv(v=-900.0))}}, "m/s"),
        "no file": ({"data": {"format": "csv"}}, "file"),
        "time too long": ({"files": {"file": ("f.csv", channel_csv())},
                           "data": {"time": "2024-01-01T00:00:00" * 3}}, "40 characters"),
    }  # fmt: skip


def test_bad_flow_files_are_refused_and_leave_nothing(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    for case, (parts, phrase) in bad_flow_uploads().items():
        r = client.post(f"{base}/flow-files", **parts)
        assert r.status_code == 422, (case, r.text)
        assert phrase in str(r.json()["detail"]), (case, r.text)
    assert client.get(f"{base}/flow-files").json() == []
    assert stored_flows(service) == ([], [])


def _raw_upload(filename: bytes, data: bytes) -> dict:
    """A multipart body with this exact filename (httpx would percent-escape control bytes)."""
    boundary = b"driftnav-test-boundary"
    body = (
        b"--" + boundary + b'\r\nContent-Disposition: form-data; name="file"; filename="'
        + filename + b'"\r\nContent-Type: text/csv\r\n\r\n' + data
        + b"\r\n--" + boundary + b"--\r\n"
    )  # fmt: skip
    return {
        "content": body,
        "headers": {"content-type": f"multipart/form-data; boundary={boundary.decode()}"},
    }


def test_upload_filenames_are_stored_safely(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    sql = "Ω'); DROP TABLE flow_files;--"
    long_name = sql + "é" * 300 + ".csv"
    cases = [
        ({"files": {"file": (long_name, channel_csv(-0.40))}}, long_name[-255:]),
        (_raw_upload(b"nul\x00and\x01bell\x07.csv", channel_csv(-0.41)), "nulandbell.csv"),
        (_raw_upload(b"../../etc/passwd.csv", channel_csv(-0.42)), "passwd.csv"),
        (_raw_upload(b"C:\\\\Users\\\\me\\\\tide.csv", channel_csv(-0.43)), "tide.csv"),
        (_raw_upload(f"{sql}.csv".encode(), channel_csv(-0.44)), f"{sql}.csv"),
    ]
    for parts, expected in cases:
        r = client.post(f"{base}/flow-files", **parts)
        assert r.status_code == 201, (expected, r.text)
        assert r.json()["filename"] == expected
    listed = client.get(f"{base}/flow-files").json()
    assert sorted(f["filename"] for f in listed) == sorted(e for _, e in cases)
    assert len(long_name[-255:]) == 255 and long_name[-255:].endswith("é.csv")
    # The files are stored under their digests only, whatever their names said.
    rows, blobs = stored_flows(service)
    assert blobs == sorted(row.sha256 for row in rows) and len(rows) == len(cases)
    assert {p.name for p in service.settings.data_dir.iterdir()} == {"blobs"}
    assert {p.name for p in (service.settings.data_dir / "blobs").iterdir()} == {"flows"}


def test_window_cannot_use_another_missions_flow_file(service):
    client = service.as_("planner")
    first = create_channel_mission(client, name="first")
    second = create_channel_mission(client, name="second")
    r = client.post(
        f"{API}/missions/{first['id']}/flow-files", files={"file": ("f.csv", channel_csv())}
    )
    assert r.status_code == 201, r.text
    flow_id = r.json()["id"]
    base = f"{API}/missions/{second['id']}"
    for file_id in (flow_id, flow_id + 100):
        window = {
            "name": "borrowed",
            "validity": {"kind": "time_of_day", "start": 0.0, "end": 0.0},
            "flow": {"kind": "file", "flow_file_id": file_id},
        }
        r = client.post(f"{base}/windows", json=window)
        assert r.status_code == 404, r.text
        assert f"'second' has no flow file {file_id}" in r.json()["detail"]
        r = client.put(f"{base}/windows/all-day", json=window)
        assert r.status_code == 404, r.text
    windows = client.get(f"{base}/windows").json()
    assert [(w["name"], w["flow"]["kind"]) for w in windows] == [("all-day", "synthetic")]


@pytest.mark.parametrize("route", ["regions/kml", "flow-files"])
def test_upload_to_unknown_mission_is_404(service, route):
    client = service.as_("planner")
    r = client.post(f"{API}/missions/999/{route}", files={"file": ("f.csv", channel_csv())})
    assert r.status_code == 404 and "999" in r.json()["detail"]
    assert stored_flows(service) == ([], [])
