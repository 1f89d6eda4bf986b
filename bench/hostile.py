"""Hostile bodies from a token holder against a real ``driftnav serve`` (issue 13).

Each probe is sent while a thread polls ``/api/v1/health``; per probe it prints the status,
the time to answer, the answer's size and the worst health latency meanwhile. Target: health
never above 1 s, no 5xx. A benchmark, not a test (``tests/web/test_hostile_input.py`` counts
the work instead of timing it)::

    .venv/bin/python bench/hostile.py
"""

from __future__ import annotations

import json
import sys
import threading
import time

import httpx
from _server import API, Server

HEALTH_TARGET_S = 1.0


class HealthPoller(threading.Thread):
    """Polls /health back to back; :meth:`worst` is the slowest answer since :meth:`reset`."""

    def __init__(self, base: str) -> None:
        super().__init__(daemon=True)
        self.base, self.stopped = base, threading.Event()
        self.lock = threading.Lock()
        self.worst_s, self.failures = 0.0, 0

    def run(self) -> None:
        with httpx.Client(base_url=self.base, timeout=60) as client:
            while not self.stopped.is_set():
                started = time.perf_counter()
                try:
                    ok = client.get(f"{API}/health").status_code == 200
                except httpx.TransportError:
                    ok = False
                elapsed = time.perf_counter() - started
                with self.lock:
                    self.worst_s = max(self.worst_s, elapsed)
                    self.failures += not ok
                time.sleep(0.02)

    def reset(self) -> None:
        with self.lock:
            self.worst_s, self.failures = 0.0, 0

    def worst(self) -> tuple[float, int]:
        with self.lock:
            return self.worst_s, self.failures


def _unknown(body: dict, count: int) -> bytes:
    return json.dumps({**body, **{f"k{i}": i for i in range(count)}}).encode()


def _flow_csv(points: int) -> bytes:
    rows = [f"{-121.52 + i * 1e-8:.8f},{38.24 + i * 1e-8:.8f},0.5,-0.1" for i in range(points)]
    return ("lon,lat,u,v\n" + "\n".join(rows) + "\n").encode()


def probes(mission: dict) -> list[tuple[str, str, str, dict]]:
    """(name, method, path, httpx keyword arguments) of every probe."""
    mid = mission["id"]
    fields = ("name", "title", "resolution_m", "padding_m", "a_max", "b_max", "a_push",
              "center_s", "shore_s", "water", "reach")  # fmt: skip
    body = {k: mission[k] for k in fields} | {"name": "hostile"}
    as_json = {"Content-Type": "application/json"}

    def raw(text: str) -> dict:
        return {"content": text.encode(), "headers": as_json}

    def extreme(field: str, literal: str) -> str:
        return json.dumps({**body, field: 1.0}).replace(f'"{field}": 1.0', f'"{field}": {literal}')

    return [
        ("mission, 50,000 unknown keys", "POST", "/missions",
         {"content": _unknown(body, 50_000), "headers": as_json}),
        ("mission, 200,000 unknown keys", "POST", "/missions",
         {"content": _unknown(body, 200_000), "headers": as_json}),
        ("solves, windows [1]*50,000", "POST", f"/missions/{mid}/solves",
         {"json": {"windows": [1] * 50_000}}),
        ("token, 50,000 unknown keys", "POST", "/tokens",
         {"content": _unknown({"name": "t", "role": "viewer"}, 50_000), "headers": as_json}),
        ("mission, resolution_m 5e-324", "POST", "/missions",
         raw(extreme("resolution_m", "5e-324"))),
        ("mission, padding_m 1e300 (PATCH)", "PATCH", f"/missions/{mid}",
         raw('{"padding_m": 1e300}')),
        ("mission, shore_s 1e999 (PATCH)", "PATCH", f"/missions/{mid}",
         raw('{"shore_s": 1e999}')),
        ("path choice named '..'", "POST", f"/missions/{mid}/path-choices",
         {"json": {"name": "..", "shore": [], "center": ["C"]}}),
        ("DELETE with a trailing slash", "DELETE", f"/missions/{mid}/path-choices/main/", {}),
        ("flow CSV, 23 MiB, 810,000 points", "POST", f"/missions/{mid}/flow-files",
         {"files": {"file": ("dense.csv", _flow_csv(810_000), "text/csv")}}),
    ]  # fmt: skip


def first_policy(client: httpx.Client, mission_id: int, timeout: float = 900) -> int:
    """The id of the mission's first stored policy, waiting for the demo's solves to store one."""
    deadline = time.monotonic() + timeout
    while not (listed := client.get(f"/missions/{mission_id}/policies").json()):
        if time.monotonic() > deadline:
            raise RuntimeError(f"no policy stored after {timeout} s")
        time.sleep(0.5)
    return listed[0]["id"]


def main() -> int:
    with Server(None) as server:
        token = server.wait_ready(120)
        auth = {"Authorization": f"Bearer {token}"}
        with httpx.Client(base_url=server.base + API, headers=auth, timeout=300) as client:
            mission = client.get("/missions").json()[0]
            poller = HealthPoller(server.base)
            poller.start()
            bad = 0
            print(f"{'probe':36} {'status':>6} {'time s':>7} {'bytes':>9} {'health max s':>12}")
            for name, method, path, kwargs in probes(mission):
                time.sleep(0.2)
                poller.reset()
                started = time.perf_counter()
                r = client.request(method, path, follow_redirects=False, **kwargs)
                elapsed = time.perf_counter() - started
                time.sleep(0.1)  # a health request in flight at the end is counted too
                worst, failures = poller.worst()
                flag = r.status_code >= 500 or worst > HEALTH_TARGET_S or failures
                bad += bool(flag)
                print(f"{name:36} {r.status_code:>6} {elapsed:>7.2f} {len(r.content):>9,} "
                      f"{worst:>12.3f}{'  <-- over target' if flag else ''}")  # fmt: skip
            r = client.get(f"/policies/{first_policy(client, mission['id'])}",
                           headers={"Host": "evil.example"})  # fmt: skip
            print(f"policy url with Host: evil.example -> {r.json().get('url')!r}")
            poller.stopped.set()
            errors = server.errors()
            print(f"server tracebacks: {dict(errors) or 'none'}")
        return 1 if bad or errors else 0


if __name__ == "__main__":
    sys.exit(main())
