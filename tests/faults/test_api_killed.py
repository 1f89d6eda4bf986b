"""The API process killed with SIGKILL (issue 7): no corrupt or partial file is ever served.

Each test runs ``driftnav serve`` as a subprocess on SQLite in its own data directory
(``tests.support.serverproc.Server``: a free loopback port, its own process group, so a kill
takes the embedded solver processes too) and restarts it on the same data after each kill. Files are
written to a temporary name, fsynced and renamed (``app.store``); a download hashes the file
again and refuses one that does not match its SHA-256, ranges included; a start removes the
temporary files a killed writer left.
"""

from __future__ import annotations

import hashlib
import os
import random
import socket
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from pyproj import Transformer

from app.core.policyfile import decode
from tests.support.missions import ORIGIN
from tests.support.serverproc import API, Server
from tests.support.webtools import create_channel_mission

_TO_LONLAT = Transformer.from_crs(32610, 4326, always_xy=True)
QUIET = {"DRIFTNAV_SEED_DEMO": "false"}


def _client(server: Server) -> httpx.Client:
    return httpx.Client(
        base_url=server.url, headers={"Authorization": f"Bearer {server.token}"}, timeout=30
    )


def _temporary(data_dir: Path) -> list[Path]:
    return sorted((data_dir / "blobs").glob("*/.tmp-*"))


def _wait_for_job(client: httpx.Client, job_id: int, timeout: float = 120) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"{API}/jobs/{job_id}").json()
        if job["status"] in ("successful", "failed", "dismissed"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} not finished: {job}")


# -- mid-upload ---------------------------------------------------------------------------


def _channel_csv(step: float) -> bytes:
    """A uniform southward current at points every ``step`` m over the test channel's reach
    and beyond (a valid flow file for it: 4 MB at 2 m)."""
    x, y = np.meshgrid(np.arange(-220.0, 221.0, step), np.arange(-20.0, 1021.0, step))
    lon, lat = _TO_LONLAT.transform(x.ravel() + ORIGIN[0], y.ravel() + ORIGIN[1])
    rows = [f"{a:.8f},{b:.8f},0.0,-0.4" for a, b in zip(lon, lat, strict=True)]
    return ("lon,lat,u,v\n" + "\n".join(rows) + "\n").encode()


class SlowUpload:
    """A multipart flow-file upload that sends its first half and then waits (until
    :meth:`finish`) before the rest, in a thread; ``outcome`` is the response or the error."""

    BOUNDARY = "driftnav-fault-test"

    def __init__(self, client: httpx.Client, url: str, data: bytes) -> None:
        head = (
            f'--{self.BOUNDARY}\r\nContent-Disposition: form-data; name="file"; '
            'filename="flow.csv"\r\nContent-Type: text/csv\r\n\r\n'
        ).encode()
        tail = f"\r\n--{self.BOUNDARY}--\r\n".encode()
        self.parts = (head + data[: len(data) // 2], data[len(data) // 2 :] + tail)
        self.size = len(head) + len(data) + len(tail)
        self.half_sent, self.release = threading.Event(), threading.Event()
        self.outcome: httpx.Response | Exception | None = None
        self.thread = threading.Thread(target=self._send, args=(client, url), daemon=True)
        self.thread.start()

    def _body(self):
        first, rest = self.parts
        for i in range(0, len(first), 2**16):
            yield first[i : i + 2**16]
        self.half_sent.set()
        self.release.wait(60)
        yield rest

    def _send(self, client: httpx.Client, url: str) -> None:
        headers = {
            "Content-Type": f"multipart/form-data; boundary={self.BOUNDARY}",
            "Content-Length": str(self.size),
        }
        try:
            self.outcome = client.post(url, content=self._body(), headers=headers)
        except Exception as error:  # the server died under it
            self.outcome = error

    def finish(self) -> Exception | httpx.Response | None:
        self.release.set()
        self.thread.join(30)
        return self.outcome


def _open_upload_spool(pid: int, spool: Path) -> list[str]:
    """The files under ``spool`` that process ``pid`` has open (Starlette's spooled upload,
    an unnamed temporary file once over 1 MB)."""
    links = []
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            links.append(os.readlink(fd))
        except FileNotFoundError:
            continue
    return [link for link in links if link.startswith(str(spool))]


def test_a_server_killed_mid_upload_keeps_nothing_of_it(tmp_path):
    data_dir, spool = tmp_path / "data", tmp_path / "spool"
    spool.mkdir()
    server = Server(data_dir, env={**QUIET, "TMPDIR": str(spool)})
    server.start()
    try:
        client = _client(server)
        mission = create_channel_mission(client)
        url = f"{API}/missions/{mission['id']}/flow-files"
        data = _channel_csv(2.0)
        assert len(data) > 3_000_000

        upload = SlowUpload(client, url, data)
        assert upload.half_sent.wait(30)
        deadline = time.monotonic() + 10  # the server is spooling the body
        while not _open_upload_spool(server.proc.pid, spool):
            assert time.monotonic() < deadline, "the server never spooled the upload"
            time.sleep(0.05)
        dead_pid = server.proc.pid
        server.kill()
        assert not isinstance(upload.finish(), httpx.Response), "the upload was answered"

        # Leftovers as killed writers leave them: one of the dead server, one very old one;
        # and the temporary file of a writer that still runs (this process), kept.
        flows = data_dir / "blobs" / "flows"
        flows.mkdir(parents=True, exist_ok=True)
        host = socket.gethostname()
        dead = flows / f".tmp-{dead_pid}.{host}.k1lled_x"
        old = flows / ".tmp-0ld5tyle"
        live = flows / f".tmp-{os.getpid()}.{host}.l1ve_wrt"
        for path in (dead, old, live):
            path.write_bytes(data[: len(data) // 3])
        os.utime(old, (time.time() - 2 * 3600,) * 2)

        server.start()
        client = _client(server)
        assert client.get(url).json() == []  # no row for the half-sent file
        assert _temporary(data_dir) == [live]
        assert sorted(p.name for p in flows.iterdir()) == [live.name]
        assert list(spool.iterdir()) == []  # the spooled half vanished with the process

        # The same file sent whole is new to the service (201, not "stored already").
        r = client.post(url, files={"file": ("flow.csv", data)})
        assert r.status_code == 201, r.text
        sha = hashlib.sha256(data).hexdigest()
        assert r.json()["sha256"] == sha and r.json()["size"] == len(data)
        assert (flows / sha).read_bytes() == data
    finally:
        server.stop()


# -- mid-write of a policy ----------------------------------------------------------------


def _check_served(client: httpx.Client, mission_id: int) -> list[dict]:
    """Every policy the API lists downloads whole, as its ETag and SHA-256 say, also in
    two ranges; its contours are there too. Returns the listed policies."""
    policies = client.get(f"{API}/missions/{mission_id}/policies").json()
    for policy in policies:
        r = client.get(policy["url"])
        assert r.status_code == 200, (policy["id"], r.status_code, r.text[:200])
        assert r.headers["etag"] == f'"{policy["sha256"]}"'
        assert hashlib.sha256(r.content).hexdigest() == policy["sha256"] and len(r.content)
        assert decode(r.content).meta.path_choice == policy["path_choice"]
        half = len(r.content) // 2
        first = client.get(policy["url"], headers={"Range": f"bytes=0-{half - 1}"})
        rest = client.get(policy["url"], headers={"Range": f"bytes={half}-"})
        assert (first.status_code, rest.status_code) == (206, 206)
        assert first.content + rest.content == r.content
        assert client.get(f"{API}/policies/{policy['id']}/contours").status_code == 200
    return policies


def _kill_near_a_write(server: Server, client: httpx.Client, data_dir: Path, rng, mode: int):
    """SIGKILL the server close to a policy write: once a solve has reported its last
    progress, either the moment a temporary blob file appears (mode 0: mid-write, when the
    poll catches it) or after a random delay (mode 1). Returns False if every job had
    finished first."""
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        jobs = client.get(f"{API}/jobs").json()
        if all(j["status"] == "successful" for j in jobs):
            return False
        if any(j["status"] == "running" and j["progress"] >= 95 for j in jobs):
            break
        time.sleep(0.02)
    if mode == 0:
        until = time.monotonic() + 3
        while not _temporary(data_dir) and time.monotonic() < until:
            pass  # a busy poll: a file lives for the few milliseconds of its write
    else:
        time.sleep(rng.uniform(0.0, 0.6))
    server.kill()
    return True


def test_a_server_killed_while_policies_are_written_serves_only_whole_files(tmp_path):
    """The demo's 8 solves on 2 embedded workers, the server (and its workers) killed
    four times near a policy write and restarted on the same data: after each restart every
    listed policy is whole, no temporary file is left, and in the end every job succeeded
    once, with one policy per (window, path choice)."""
    data_dir = tmp_path / "data"
    server = Server(
        data_dir,
        env={"DRIFTNAV_WORKERS": "2", "DRIFTNAV_JOB_LEASE_S": "1",
             "DRIFTNAV_JOB_MAX_ATTEMPTS": "20"},
    )  # fmt: skip
    rng = random.Random(7)
    kills, caught_mid_write = 0, 0
    server.start()
    try:
        client = _client(server)
        (mission,) = client.get(f"{API}/missions").json()
        while kills < 4 and _kill_near_a_write(server, client, data_dir, rng, kills % 2):
            kills += 1
            caught_mid_write += bool(_temporary(data_dir))
            server.start()
            client = _client(server)
            assert _temporary(data_dir) == []
            _check_served(client, mission["id"])
        assert kills >= 2, "the solves finished before the server could be killed"

        deadline = time.monotonic() + 180
        while True:
            jobs = client.get(f"{API}/jobs").json()
            assert not any(j["status"] == "failed" for j in jobs), jobs
            if len(jobs) == 8 and all(j["status"] == "successful" for j in jobs):
                break
            assert time.monotonic() < deadline, [(j["status"], j["attempts"]) for j in jobs]
            time.sleep(0.2)
        policies = _check_served(client, mission["id"])
        assert len(policies) == 8  # the demo's 4 windows × 2 path choices
        assert len({(p["window"], p["path_choice"]) for p in policies}) == 8
        assert {j["policy_id"] for j in jobs} == {p["id"] for p in policies}
        assert sum(j["attempts"] for j in jobs) > 6  # some kill landed on a running solve
        assert all(j["attempts"] <= kills + 1 for j in jobs)
        print(f"{kills} kills, {caught_mid_write} with a temporary file present")
    finally:
        server.stop()


# -- checksum verified on read ------------------------------------------------------------


def test_a_policy_file_damaged_after_it_was_served_is_refused(tmp_path):
    data_dir = tmp_path / "data"
    server = Server(data_dir, env=QUIET)
    server.start()
    try:
        client = _client(server)
        mission = create_channel_mission(client)
        r = client.post(f"{API}/missions/{mission['id']}/solves", json={})
        (job,) = r.json()["jobs"]
        job = _wait_for_job(client, job["id"])
        assert job["status"] == "successful", job
        policy = client.get(f"{API}/policies/{job['policy_id']}").json()
        good = client.get(policy["url"])
        assert good.status_code == 200  # served, so checked once already by this process
        assert client.get(policy["url"], headers={"Range": "bytes=100-"}).status_code == 206

        path = data_dir / "blobs" / "policies" / policy["sha256"]
        with path.open("r+b") as f:  # one byte flipped in place, size unchanged
            f.seek(len(good.content) // 2)
            f.write(bytes([good.content[len(good.content) // 2] ^ 0xFF]))
        for headers in ({}, {"Range": "bytes=100-"}, {"Range": f"bytes={len(good.content) // 2}-"},
                        {"If-Range": f'"{policy["sha256"]}"', "Range": "bytes=0-99"}):  # fmt: skip
            r = client.get(policy["url"], headers=headers)
            assert r.status_code == 500, (headers, r.status_code)
            detail = r.json()["detail"]
            assert f"policies/{policy['sha256']}" in detail and "SHA-256" in detail, detail
            assert str(data_dir) not in detail  # names the blob, not the server's path
        # A drifter whose copy is the good one is still told it is current.
        r = client.get(policy["url"], headers={"If-None-Match": f'"{policy["sha256"]}"'})
        assert r.status_code == 304

        path.write_bytes(good.content)  # repaired (restored from a backup): served again
        r = client.get(policy["url"])
        assert r.status_code == 200 and r.content == good.content
    finally:
        server.stop()
