"""The built browser app served at / beside the API: index, hashed assets, SPA fallback,
security headers, the not-built page, and the API's own 404/405 left alone."""

from __future__ import annotations

import pytest

from app.api.frontend import content_security_policy, tile_origin

API = "/api/v1"
INDEX = b"<!doctype html><title>driftnav</title><div id=app></div>"
SCRIPT = b"console.log('driftnav')\n"
TILES = "https://{s}.tile.openstreetmap.org/{z}/{x}/{y}.png"


@pytest.fixture
def dist(tmp_path):
    root = tmp_path / "dist"
    (root / "assets").mkdir(parents=True)
    (root / "index.html").write_bytes(INDEX)
    (root / "assets" / "x.js").write_bytes(SCRIPT)
    (root / "favicon.ico").write_bytes(b"\x00\x00\x01\x00")
    (tmp_path / "secret.txt").write_text("outside the frontend")
    return root


def check_page_headers(r, tiles: str | None = None) -> None:
    csp = r.headers["Content-Security-Policy"]
    directives = dict(d.strip().split(" ", 1) for d in csp.split(";"))
    assert directives["default-src"] == "'self'"
    assert directives["script-src"] == "'self'"
    assert directives["connect-src"] == "'self'"
    assert directives["frame-ancestors"] == "'none'"
    assert directives["img-src"] == " ".join(filter(None, ["'self' data: blob:", tiles]))
    assert r.headers["X-Content-Type-Options"] == "nosniff"
    assert r.headers["Referrer-Policy"] == "no-referrer"
    assert r.headers["X-Frame-Options"] == "DENY"


def test_index_assets_and_spa_fallback(service_factory, dist):
    service = service_factory(frontend_dir=dist, tile_url=TILES)
    client = service.client
    r = client.get("/")
    assert r.status_code == 200 and r.content == INDEX
    assert r.headers["content-type"].startswith("text/html")
    assert r.headers["Cache-Control"] == "no-cache"
    check_page_headers(r, "https://*.tile.openstreetmap.org")
    r = client.get("/assets/x.js")
    assert r.status_code == 200 and r.content == SCRIPT
    assert "javascript" in r.headers["content-type"]
    assert r.headers["Cache-Control"] == "public, max-age=31536000, immutable"
    check_page_headers(r, "https://*.tile.openstreetmap.org")
    assert client.get("/favicon.ico").content == b"\x00\x00\x01\x00"
    # The app's own routes (deep links, reloads) answer index.html.
    for path in ("/planner", "/missions/3/windows/ebb", "/dashboard?drifter=4", "/index.html"):
        r = client.get(path)
        assert r.status_code == 200 and r.content == INDEX, path
        assert r.headers["Cache-Control"] == "no-cache", path
    r = client.head("/")
    assert r.status_code == 200 and r.content == b""
    # A missing asset is a 404, not HTML a browser would try to run as a script.
    r = client.get("/assets/gone.js")
    assert r.status_code == 404 and b"<" not in r.content


def test_api_paths_are_untouched(service_factory, dist):
    client = service_factory(frontend_dir=dist).client
    for path in (f"{API}/nope", f"{API}/", "/api", "/api/v2/missions", f"{API}/missions/1/nope"):
        r = client.get(path)
        assert r.status_code == 404, path
        assert r.json() == {"detail": "Not Found"}, path
    # A wrong method on an API route is still the API's 405, not the frontend.
    r = client.delete(f"{API}/health")
    assert r.status_code == 405 and r.json() == {"detail": "Method Not Allowed"}
    assert client.get(f"{API}/health").json()["status"] == "ok"
    assert client.get(f"{API}/openapi.json").json()["info"]["title"] == "driftnav"
    # The API's answers carry the API's CSP, not the page's (app.api.security).
    assert client.get(f"{API}/health").headers["Content-Security-Policy"] == (
        "default-src 'none'; frame-ancestors 'none'"
    )
    # Writes to frontend paths are refused.
    r = client.post("/planner", json={})
    assert r.status_code == 405 and r.headers["Allow"] == "GET, HEAD"


def test_no_path_leaves_the_frontend_directory(service_factory, dist):
    client = service_factory(frontend_dir=dist).client
    hostile = [
        "/assets/../../secret.txt",
        "/assets/%2e%2e/%2e%2e/secret.txt",
        "/assets/..%2f..%2fsecret.txt",
        "/..%2fsecret.txt",
        "/%2e%2e/secret.txt",
        "/assets/%00.js",
        "/assets/",
        "/assets",
        "/" + "a" * 5000,
        "/assets/" + "b" * 5000 + ".js",
    ]
    for path in hostile:
        r = client.get(path)
        assert b"outside the frontend" not in r.content, path
        assert r.status_code in (200, 404), (path, r.status_code)
        if r.status_code == 200:
            assert r.content == INDEX, path


def test_without_a_build_the_page_says_how_to_build_it(service_factory, tmp_path):
    empty = tmp_path / "not-built"
    empty.mkdir()
    for directory in (empty, tmp_path / "missing"):
        service = service_factory(frontend_dir=directory)
        for path in ("/", "/planner"):
            r = service.client.get(path)
            assert r.status_code == 503, (directory, path)
            assert r.headers["content-type"].startswith("text/html")
            assert "not built" in r.text and "make run" in r.text
            assert "DRIFTNAV_FRONTEND_DIR" in r.text
            check_page_headers(r)
        assert service.client.get("/assets/x.js").status_code == 404
        assert service.client.get(f"{API}/health").status_code == 200
        service.stop()


def test_building_while_serving_takes_effect(service_factory, tmp_path):
    root = tmp_path / "later"
    client = service_factory(frontend_dir=root).client
    assert client.get("/").status_code == 503
    root.mkdir()
    (root / "index.html").write_bytes(INDEX)
    assert client.get("/").content == INDEX


@pytest.mark.parametrize(
    ("url", "origin"),
    [
        ("", None),
        ("/tiles/{z}/{x}/{y}.png", None),  # same origin: 'self' covers it
        (TILES, "https://*.tile.openstreetmap.org"),
        ("http://10.0.0.5:8080/osm/{z}/{x}/{y}.png", "http://10.0.0.5:8080"),
        ("https://tiles.example.org/{z}/{x}/{y}.png?key=abc", "https://tiles.example.org"),
        ("https://user:pw@tiles.example.org/{z}.png", "https://tiles.example.org"),
        ("javascript:alert(1)", None),
        ("https://evil.example; script-src *", None),
        ("https://a.example\r\nX-Injected: 1/{z}", None),
        ("https://{z}-{x}.example.org/t.png", None),
        ("ftp://tiles.example.org/{z}", None),
    ],
)
def test_tile_origin(url, origin):
    assert tile_origin(url) == origin
    csp = content_security_policy(url)
    assert "\n" not in csp and "\r" not in csp
    assert csp.count(";") == 9  # no injected directive


def test_tile_origin_is_in_the_img_source(service_factory, dist):
    tiles = "http://10.0.0.5:8080/osm/{z}/{x}/{y}.png"
    r = service_factory(frontend_dir=dist, tile_url=tiles).client.get("/")
    check_page_headers(r, "http://10.0.0.5:8080")
