"""Policy download under load: a real ``driftnav serve`` and 100 concurrent drifters on loopback.

Usage: ``.venv/bin/python bench/download.py [--clients 100] [--requests 20] [--resumes 5]
[--json] [--database-url postgresql+psycopg://user:pw@127.0.0.1:5432/any]``.

Starts ``driftnav serve --local-admin`` on a temporary data directory and a free loopback port
(SQLite, or a new database made on ``--database-url``'s server and dropped afterwards), waits
for the demo mission's solves, then runs three phases with one keep-alive HTTP/1.1 connection
per simulated client (httpx):

- **full**: ``--requests`` downloads per client of whole policy files; every body's SHA-256
  must equal its ``ETag``;
- **304**: the same number of requests with ``If-None-Match: <ETag>``; every answer must be
  304 with an empty body;
- **resume**: ``--resumes`` per client of ``Range: bytes=0-<half-1>`` then
  ``Range: bytes=<half>-``; both must be 206 with the right ``Content-Range`` and the two parts
  must make the file.

Latency is per request (send to last body byte); throughput is requests (or body bytes, MB =
10⁶ B) over the phase's wall time. Client and server share this machine's cores, so the figures
are a lower bound of what the server alone can do; the server's and the client's CPU seconds
per phase show how the cores were split. Exits 1 if any check failed, the server logged a
traceback, or a phase overran ``--phase-budget`` (then the later phases are skipped).
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import os
import signal
import sys
import time
from collections import Counter
from dataclasses import dataclass, field

import httpx
import numpy as np
from _server import API, Server, tree_cpu_s, wait_solved


@dataclass
class Phase:
    """What one phase measured: latencies (s), statuses, failed checks, bytes, wall time."""

    name: str
    latencies: list[float] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)
    failures: Counter = field(default_factory=Counter)
    body_bytes: int = 0
    wall_s: float = 0.0
    server_cpu_s: float = 0.0
    client_cpu_s: float = 0.0

    def fail(self, what: str) -> None:
        self.failures[what] += 1

    def figures(self) -> dict:
        lat = np.asarray(self.latencies) * 1e3
        pct = np.percentile(lat, [50, 90, 99]) if lat.size else [float("nan")] * 3
        return {
            "requests": len(self.latencies),
            "p50_ms": round(float(pct[0]), 2),
            "p90_ms": round(float(pct[1]), 2),
            "p99_ms": round(float(pct[2]), 2),
            "max_ms": round(float(lat.max()), 2) if lat.size else float("nan"),
            "req_per_s": round(len(self.latencies) / self.wall_s, 1),
            "mb_per_s": round(self.body_bytes / self.wall_s / 1e6, 2),
            "wall_s": round(self.wall_s, 2),
            "server_cpu_s": round(self.server_cpu_s, 2),
            "client_cpu_s": round(self.client_cpu_s, 2),
            "statuses": {str(k): v for k, v in sorted(self.statuses.items())},
            "failures": dict(self.failures),
        }


@dataclass(frozen=True)
class PolicyFile:
    id: int
    url: str
    etag: str
    data: bytes


def demo_policies(base: str, token: str, timeout: float) -> list[PolicyFile]:
    """Wait until every job is successful, then fetch the demo mission's policy files."""
    headers = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=base, headers=headers, timeout=30) as client:
        wait_solved(client, timeout)
        (mission,) = client.get(f"{API}/missions").raise_for_status().json()
        listed = client.get(f"{API}/missions/{mission['id']}/policies").raise_for_status().json()
        files = []
        for p in listed:
            r = client.get(p["url"]).raise_for_status()
            if hashlib.sha256(r.content).hexdigest() != p["sha256"] or len(r.content) != p["size"]:
                raise RuntimeError(f"policy {p['id']}: the file does not match its metadata")
            files.append(PolicyFile(p["id"], p["url"], f'"{p["sha256"]}"', r.content))
    return files


async def _timed(phase: Phase, client: httpx.AsyncClient, url: str, headers: dict):
    """One GET; records its latency and status, or the transport error as a failure."""
    start = time.perf_counter()
    try:
        r = await client.get(url, headers=headers)
    except httpx.HTTPError as exc:
        phase.fail(f"{type(exc).__name__}")
        return None
    phase.latencies.append(time.perf_counter() - start)
    phase.statuses[r.status_code] += 1
    phase.body_bytes += len(r.content)
    return r


async def full(phase: Phase, client, files: list[PolicyFile], offset: int, n: int) -> None:
    for i in range(n):
        f = files[(offset + i) % len(files)]
        r = await _timed(phase, client, f.url, {})
        if r is None:
            continue
        if r.status_code != 200:
            phase.fail(f"status {r.status_code}")
        elif f'"{hashlib.sha256(r.content).hexdigest()}"' != r.headers.get("etag"):
            phase.fail("body SHA-256 != ETag")
        elif r.headers["etag"] != f.etag:
            phase.fail("ETag != listed sha256")


async def not_modified(phase: Phase, client, files: list[PolicyFile], offset: int, n: int) -> None:
    for i in range(n):
        f = files[(offset + i) % len(files)]
        r = await _timed(phase, client, f.url, {"If-None-Match": f.etag})
        if r is None:
            continue
        if r.status_code != 304:
            phase.fail(f"status {r.status_code}")
        elif r.content:
            phase.fail("304 with a body")
        elif r.headers.get("etag") != f.etag:
            phase.fail("304 ETag != listed sha256")


async def resume(phase: Phase, client, files: list[PolicyFile], offset: int, n: int) -> None:
    for i in range(n):
        f = files[(offset + i) % len(files)]
        size, half = len(f.data), len(f.data) // 2
        parts = []
        for first, last in ((0, half - 1), (half, size - 1)):
            spec = f"bytes={first}-{last if first == 0 else ''}"
            r = await _timed(phase, client, f.url, {"Range": spec})
            if r is None:
                break
            if r.status_code != 206:
                phase.fail(f"status {r.status_code}")
                break
            if r.headers.get("content-range") != f"bytes {first}-{last}/{size}":
                phase.fail("wrong Content-Range")
                break
            parts.append(r.content)
        else:
            if b"".join(parts) != f.data:
                phase.fail("parts do not make the file")


async def run_phases(base: str, token: str, files, args, pid: int) -> list[Phase]:
    """Open one keep-alive connection per client, then run the three phases in turn. A phase
    still running after ``args.phase_budget`` s is cut short (its unfinished clients count as
    failures) and the later phases are skipped: a stalled server must not hang the run."""
    limits = httpx.Limits(max_connections=1, max_keepalive_connections=1, keepalive_expiry=None)
    pool = [
        httpx.AsyncClient(
            base_url=base,
            headers={"Authorization": f"Bearer {token}"},
            limits=limits,
            timeout=httpx.Timeout(120),
            http1=True,
            http2=False,
        )
        for _ in range(args.clients)
    ]
    try:
        phases = []
        for name, body, n in (
            ("connect", not_modified, 1),  # opens every connection: TCP + first request
            ("full", full, args.requests),
            ("304", not_modified, args.requests),
            ("resume", resume, args.resumes),
        ):
            phase = Phase(name)
            cpu0, server0, t0 = time.process_time(), tree_cpu_s(pid), time.perf_counter()
            tasks = [asyncio.create_task(body(phase, c, files, i, n)) for i, c in enumerate(pool)]
            _, pending = await asyncio.wait(tasks, timeout=args.phase_budget)
            for task in pending:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            if pending:
                phase.failures[f"client unfinished after {args.phase_budget:g} s"] = len(pending)
            phase.wall_s = time.perf_counter() - t0
            phase.server_cpu_s = tree_cpu_s(pid) - server0
            phase.client_cpu_s = time.process_time() - cpu0
            print(
                f"  {name}: {len(phase.latencies)} requests, {phase.wall_s:.1f} s", file=sys.stderr
            )
            phases.append(phase)
            if pending:
                print(f"  {name} stalled: later phases skipped", file=sys.stderr)
                break
        return phases
    finally:
        await asyncio.gather(*(c.aclose() for c in pool))


def table(result: dict) -> str:
    cols = ("requests", "p50_ms", "p90_ms", "p99_ms", "max_ms", "req_per_s", "mb_per_s")
    cols += ("server_cpu_s", "client_cpu_s", "statuses", "failures")
    heads = ("requests", "p50 ms", "p90 ms", "p99 ms", "max ms", "req/s", "MB/s")
    heads += ("server CPU s", "client CPU s", "statuses", "failed checks")
    rows = [("phase", *heads)]
    for name, fig in result["phases"].items():
        cells = {
            **fig,
            "failures": sum(fig["failures"].values()),
            "statuses": " ".join(f"{k}:{v}" for k, v in fig["statuses"].items()),
        }
        rows.append((name, *(str(cells[c]) for c in cols)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=100, help="concurrent clients")
    parser.add_argument("--requests", type=int, default=20, help="full and 304 GETs per client")
    parser.add_argument("--resumes", type=int, default=5, help="two-part Range resumes per client")
    parser.add_argument(
        "--database-url",
        help="a PostgreSQL server URL with a role that may CREATE DATABASE; "
        "a new database is made on it and dropped afterwards (default: SQLite)",
    )
    parser.add_argument("--startup-timeout", type=float, default=180, help="s for health + jobs")
    parser.add_argument(
        "--phase-budget", type=float, default=60, help="s a phase may take before it is cut"
    )
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()
    if min(args.clients, args.requests, args.resumes) < 1:
        parser.error("--clients, --requests and --resumes must be at least 1")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so the server is still stopped

    with Server(args.database_url) as server:
        print(f"driftnav serve on {server.base} (data in {server.tmp})", file=sys.stderr)
        start = time.monotonic()
        token = server.wait_ready(args.startup_timeout)
        files = demo_policies(server.base, token, args.startup_timeout)
        print(
            f"  demo solved, {len(files)} policies, {time.monotonic() - start:.1f} s",
            file=sys.stderr,
        )
        phases = asyncio.run(run_phases(server.base, token, files, args, server.proc.pid))
        errors = server.errors()
    by_name = {p.name: p.figures() for p in phases}
    result = {
        "database": "postgresql" if args.database_url else "sqlite",
        "clients": args.clients,
        "requests_per_client": args.requests,
        "resumes_per_client": args.resumes,
        "policies": len(files),
        "file_bytes": sorted({len(f.data) for f in files}),
        "cpus": os.cpu_count(),
        "ratio_304_to_full_req_per_s": (
            round(by_name["304"]["req_per_s"] / by_name["full"]["req_per_s"], 2)
            if "304" in by_name
            else None
        ),
        "server_errors": dict(errors),
        "phases": by_name,
    }
    failed = sum(sum(p.failures.values()) for p in phases)
    result["ok"] = failed == 0 and not errors
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(
            f"{args.clients} clients × {args.requests} GETs (resume: × {args.resumes} two-part "
            f"Range resumes), one keep-alive HTTP/1.1 connection each; {result['database']}; "
            f"{len(files)} policy files of {min(result['file_bytes']):,}–"
            f"{max(result['file_bytes']):,} B"
        )
        print(table(result))
        ratio = result["ratio_304_to_full_req_per_s"]
        print(f"304 / full throughput (req/s): {'—' if ratio is None else f'{ratio}×'}")
        print(
            f"client and server share this machine's {os.cpu_count()} cores: the figures are a "
            "lower bound of what the server alone can do"
        )
        for line, count in errors.items():
            print(f"server error × {count}: {line}")
        for phase in phases:
            for what, count in phase.failures.items():
                print(f"{phase.name}: {what} × {count}")
        if result["ok"]:
            print("all checks passed")
        else:
            print(f"FAILED: {failed} failed checks, {errors.total()} server tracebacks")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
