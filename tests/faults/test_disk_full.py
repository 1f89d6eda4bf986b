"""A full data directory (issue 7): a clear error, and no half-written policy or upload.

The data directory is a small tmpfs mounted for the test (the tests run as root, as ``make
test`` does here; the database is a SQLite file outside it), filled with a filler file until
a page or a few are left. A solve whose policy file no longer fits must fail naming the full
data directory and leave neither a file nor a row; an upload that no longer fits is a 507
that leaves neither. With the space freed, the same job retried and the same upload succeed.
The default layout, SQLite in the data directory, answers 507 (telemetry: 503) and recovers.
"""

from __future__ import annotations

import os
import subprocess
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from pyproj import Transformer
from sqlalchemy import func, select

from app.core.fixes import Fix
from app.db.models import FlowFile, Job, Policy
from app.store import sha256_hex
from app.telemetry import encode_line
from tests.support.missions import ORIGIN
from tests.support.webtools import (
    channel_spec,
    create_channel_mission,
    mission_body,
    start_service,
    wait_for_jobs,
)

API = "/api/v1"
PAGE = 4096
FULL = "the data directory (DRIFTNAV_DATA_DIR) is full"


class Disk:
    """A tmpfs at ``path``, filled up to ``leave`` free bytes by ``path/filler``."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.filler = path / "filler"

    def free(self) -> int:
        st = os.statvfs(self.path)
        return st.f_bavail * st.f_frsize

    def fill(self, leave: int) -> None:
        with self.filler.open("ab") as f:
            f.write(b"\0" * (self.free() - leave))
        assert self.free() == leave, (self.free(), leave)

    def empty(self) -> None:
        self.filler.unlink()

    def files(self) -> dict[str, bytes]:
        """Every file under the data directory but the filler, by relative path."""
        return {
            str(p.relative_to(self.path)): p.read_bytes()
            for p in sorted(self.path.rglob("*"))
            if p.is_file() and p != self.filler
        }


def assert_only_whole_blobs(disk: Disk) -> None:
    """No temporary file, and every content-addressed file matches its name's SHA-256;
    a policy's contours and previews only beside its policy file."""
    files = disk.files()
    assert [name for name in files if ".tmp-" in name] == []
    for name, data in files.items():
        kind, _, base = name.removeprefix("blobs/").partition("/")
        if kind in ("policies", "flows"):
            assert sha256_hex(data) == base, f"{name} does not match its digest"
        else:
            assert f"blobs/policies/{base.split('.')[0]}" in files, f"{name} has no policy"


@pytest.fixture
def disk(tmp_path):
    path = tmp_path / "data"
    path.mkdir()
    mount = ["mount", "-t", "tmpfs", "-o", "size=1m,mode=0755", "tmpfs", str(path)]
    done = subprocess.run(mount, capture_output=True, text=True)
    if done.returncode != 0:
        pytest.fail(
            "the disk-full tests mount a 1 MiB tmpfs as the data directory, which needs root "
            f"(CAP_SYS_ADMIN); `{' '.join(mount)}` said: {done.stderr.strip()}"
        )
    try:
        yield Disk(path)
    finally:
        subprocess.run(["umount", str(path)], check=True)


@pytest.fixture
def service(disk, tmp_path):
    service = start_service(f"sqlite:///{tmp_path / 'db.sqlite3'}", disk.path, job_max_attempts=2)
    yield service
    service.stop()


def _rows(service, model, **where) -> int:
    with service.client.app.state.runtime.sessions() as s:
        query = select(func.count()).select_from(model).filter_by(**where)
        return s.scalar(query)


def test_a_solve_that_cannot_store_its_policy_fails_saying_so_and_stores_nothing(service, disk):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    body = {"name": "d-1", "mission_id": mission["id"], "path_choice": "only"}
    manifest = f"{API}/drifters/{client.post(f'{API}/drifters', json=body).json()['id']}/manifest"
    before = disk.files()
    disk.fill(leave=PAGE)  # one page: the policy file is written in part, then ENOSPC

    r = client.post(f"{API}/missions/{mission['id']}/solves", json={})
    assert r.status_code == 202, r.text
    [job] = r.json()["jobs"]
    [failed] = wait_for_jobs(client, [job["id"]], timeout=180)
    assert failed["status"] == "failed", failed
    assert failed["error"].startswith("gave up after 2 attempts: StorageFull: " + FULL), failed
    assert "policy file could not be written" in failed["error"]
    assert "free disk space there and retry" in failed["error"]
    assert "Errno" not in failed["error"] and "/" not in failed["error"]  # no server paths
    assert failed["policy_id"] is None
    assert _rows(service, Policy, mission_id=mission["id"]) == 0
    assert disk.files() == before  # nothing left: no part, no temporary file
    assert disk.free() == PAGE
    assert client.get(f"{API}/missions/{mission['id']}/policies").json() == []
    served = client.get(manifest).json()
    assert (served["policies"], served["missing"]) == ([], ["all-day"])

    disk.empty()
    r = client.post(f"{API}/jobs/{job['id']}/retry")
    assert r.status_code == 200, r.text
    [done] = wait_for_jobs(client, [job["id"]], timeout=180)
    assert done["status"] == "successful" and done["error"] is None, done
    policy = client.get(f"{API}/policies/{done['policy_id']}").json()
    file = client.get(f"{API}/policies/{done['policy_id']}/file")
    assert file.status_code == 200 and sha256_hex(file.content) == policy["sha256"]
    assert len(file.content) > PAGE  # it could not have fitted
    [entry] = client.get(manifest).json()["policies"]
    assert (entry["policy_id"], entry["sha256"]) == (policy["id"], policy["sha256"])
    assert_only_whole_blobs(disk)


def test_a_solve_whose_contours_do_not_fit_removes_its_policy_file_again(service, disk):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    before = disk.files()
    disk.fill(leave=4 * PAGE)  # the 4 kB policy file fits, its ~28 kB contours do not

    r = client.post(f"{API}/missions/{mission['id']}/solves", json={})
    [job] = r.json()["jobs"]
    [failed] = wait_for_jobs(client, [job["id"]], timeout=180)
    assert failed["status"] == "failed", failed
    assert "StorageFull: " + FULL + ": a " in failed["error"], failed
    assert "contour file could not be written" in failed["error"]
    assert _rows(service, Policy, mission_id=mission["id"]) == 0
    assert disk.files() == before and disk.free() == 4 * PAGE


_TO_LONLAT = Transformer.from_crs(32610, 4326, always_xy=True)  # the channel's UTM zone


def channel_csv(spacing: float) -> bytes:
    """A uniform 0.4 m/s downstream current at points every ``spacing`` m over the test
    channel (water x = −60…60 m, y = 0…1000 m about ``ORIGIN``) and around it."""
    x, y = np.meshgrid(np.arange(-100.0, 101.0, spacing), np.arange(-20.0, 1021.0, spacing))
    lon, lat = _TO_LONLAT.transform(x.ravel() + ORIGIN[0], y.ravel() + ORIGIN[1])
    rows = [f"{a:.8f},{b:.8f},0.0,-0.4" for a, b in zip(lon, lat, strict=True)]
    return ("lon,lat,u,v\n" + "\n".join(rows) + "\n").encode()


def test_an_upload_that_does_not_fit_is_a_507_and_leaves_nothing(service, disk):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    url = f"{API}/missions/{mission['id']}/flow-files"
    data = channel_csv(10.0)
    assert len(data) > 8 * PAGE
    before = disk.files()
    disk.fill(leave=2 * PAGE)

    r = client.post(url, files={"file": ("flow.csv", data)})
    assert r.status_code == 507, r.text
    detail = r.json()["detail"]
    assert detail.startswith(FULL + f": a {len(data):,}-byte flow file could not be written")
    assert detail.endswith("nothing was stored; free disk space there and retry")
    assert _rows(service, FlowFile, mission_id=mission["id"]) == 0
    assert client.get(url).json() == []
    assert disk.files() == before and disk.free() == 2 * PAGE

    disk.empty()
    r = client.post(url, files={"file": ("flow.csv", data)})
    assert r.status_code == 201, r.text
    assert r.json()["sha256"] == sha256_hex(data)
    assert_only_whole_blobs(disk)
    assert _rows(service, Job) == 0  # an upload alone solves nothing


def test_sqlite_in_the_full_data_directory_answers_507_and_loses_no_fix(disk):
    """The default layout: the SQLite database in the data directory fills with it. Writes
    that need a new page answer 507 (telemetry 503 with Retry-After, so a drifter keeps its
    fixes and resends); nothing is half-written, and everything works once space is freed."""
    service = start_service(f"sqlite:///{disk.path / 'driftnav.sqlite3'}", disk.path)
    try:
        client = service.as_("planner")
        mission = create_channel_mission(client)
        body = {"name": "d-1", "mission_id": mission["id"], "path_choice": "only"}
        drifter = client.post(f"{API}/drifters", json=body).json()
        line = (encode_line(_recent_fix()) + "\n").encode()
        device = {"Authorization": f"Bearer {drifter['token']}", "Content-Type": "text/plain"}
        disk.fill(leave=0)

        spec = channel_spec()
        r = client.post(f"{API}/missions", json=mission_body(spec, name="second"))
        assert r.status_code == 507, r.text
        assert r.json()["detail"].startswith("the database's disk is full (with SQLite, the data")
        r = client.post(f"{API}/telemetry", content=line, headers=device)
        assert r.status_code == 503 and r.headers["Retry-After"] == "5", r.text
        assert r.json()["detail"].startswith("nothing was stored: the database's disk is full")
        assert [m["name"] for m in client.get(f"{API}/missions").json()] == ["channel"]
        assert client.get(f"{API}/drifters/{drifter['id']}/fixes").json() == []

        disk.empty()
        r = client.post(f"{API}/missions", json=mission_body(spec, name="second"))
        assert r.status_code == 201, r.text
        r = client.post(f"{API}/telemetry", content=line, headers=device)
        assert r.text == "OK 1 0 0\n", r.text  # stored now, and not before
    finally:
        service.stop()


def _recent_fix() -> Fix:
    t = datetime.now(UTC).replace(microsecond=0) - timedelta(seconds=5)
    return Fix(t=t, lat=38.2385, lon=-121.5195, mode="drift", seq=0)
