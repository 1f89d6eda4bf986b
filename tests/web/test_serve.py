"""`driftnav serve --local-admin` as `make run` starts it: a real uvicorn process on loopback."""

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(data_dir: Path, port: int) -> subprocess.Popen:
    env = {**os.environ, "DRIFTNAV_DATA_DIR": str(data_dir), "DRIFTNAV_PORT": str(port)}
    env.pop("DRIFTNAV_DATABASE_URL", None)
    env.pop("DRIFTNAV_DASK_SCHEDULER", None)
    return subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--local-admin"],
        env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def _wait_healthy(base: str, process: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(f"server exited: {process.stdout.read()}")
        try:
            if httpx.get(f"{base}/api/v1/health", timeout=2).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise AssertionError("server did not become healthy")


def _stop(process: subprocess.Popen) -> str:
    process.terminate()
    try:
        out, _ = process.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    return out


@pytest.fixture
def data_dir(tmp_path):
    return tmp_path / "data"


def test_serve_seeds_solves_demo_and_keeps_the_local_token(data_dir):
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    process = _serve(data_dir, port)
    try:
        _wait_healthy(base, process)
        token = (data_dir / "local-admin.token").read_text().strip()
        assert oct((data_dir / "local-admin.token").stat().st_mode & 0o777) == "0o600"
        auth = {"Authorization": f"Bearer {token}"}
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            jobs = httpx.get(f"{base}/api/v1/jobs", headers=auth).json()
            if len(jobs) == 8 and all(j["status"] == "successful" for j in jobs):
                break
            assert not any(j["status"] == "failed" for j in jobs), jobs
            time.sleep(0.5)
        else:
            raise AssertionError(f"demo not solved: {[j['status'] for j in jobs]}")
        assert httpx.get(f"{base}/api/v1/jobs").status_code == 401
    finally:
        out = _stop(process)
    assert token in out and f"{base}/api/v1/docs" in out

    process = _serve(data_dir, port)  # a restart reuses the token and does not reseed
    try:
        _wait_healthy(base, process)
        jobs = httpx.get(f"{base}/api/v1/jobs", headers=auth).json()
        assert len(jobs) == 8  # the demo's 4 windows × 2 path choices
    finally:
        _stop(process)
