"""Fleet load: 1,000 GSM drifters and 20 operators' dashboards against a real server on loopback.

Usage: ``.venv/bin/python bench/load.py [--config sqlite|postgresql|cluster ...]
[--duration 600] [--drifters 1000] [--operators 20] [--processes 3] [--batch 1]
[--database-url postgresql+psycopg://user:pw@127.0.0.1:5432/any] [--json]``.

Configurations (``--config``, repeatable; default all three in turn):

- ``sqlite``: one ``driftnav serve`` on SQLite in its data directory (what ``make run`` runs);
- ``postgresql``: one ``driftnav serve`` on a new database on ``--database-url``'s server
  (default ``$DRIFTNAV_TEST_POSTGRES_URL``), dropped afterwards;
- ``cluster``: ``--processes`` × ``driftnav serve`` on one new PostgreSQL database and one
  data directory behind Debian's nginx running ``deploy/nginx/default.conf.template``, the
  scale-out deployment of ``docs/deployment.md`` (``bench/_cluster.py``, which
  ``tests/deploy/test_scale_out.py`` uses too).

Each waits for the demo's solves (embedded workers, so no solver competes for the cores during
the load), registers ``--drifters`` drifters, then for ``--duration`` s runs, in this one
asyncio process, the drifters of ``bench/ingest.py`` (one fix every 2 s each, DN1 lines, open
loop over ``--connections`` keep-alive connections; ``--batch K`` sends K fixes every 2K s)
and ``--operators`` dashboards doing what ``frontend/src/dashboard/index.ts`` does once open:
an SSE connection to ``/api/v1/stream`` (every message read and counted), ``GET /fleet`` and
``GET /events?open=true&limit=1000`` every 10 s while fixes arrive (staggered), and the event
list again 300 ms after a streamed ``event`` message (coalesced). The page-open loads (one
track history per drifter, three at a time) are not repeated: they happen once per page.

Printed per configuration: ingest latency p50/p99 (scheduled time → reply) and error rate,
fixes offered / acknowledged / stored (zero loss: the stored fixes are read back and compared
with the acknowledged ones), operator request p50/p99 and errors, SSE messages per operator,
and the CPU seconds of the server processes (nginx included) and of this load generator,
which share the machine's cores. Exits 1 if any configuration lost a fix (an acknowledged fix
missing, an unacknowledged or doubled one stored), 0 otherwise; whether the server kept up is
reported, not judged.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import sys
import time
from collections import Counter
from dataclasses import dataclass, field

import httpx
import numpy as np
from _cluster import API, Cluster
from ingest import figures, load, pct, register, stored_seqs

CONFIGS = ("sqlite", "postgresql", "cluster")
POLL_S = 10.0  # the dashboard's summary/events refresh while fixes arrive
EVENTS_RELOAD_S = 0.3  # the dashboard reloads the event list this long after an event message


@dataclass
class Operators:
    """What the dashboards measured."""

    latencies: dict[str, list[float]] = field(default_factory=lambda: {"fleet": [], "events": []})
    statuses: Counter = field(default_factory=Counter)
    errors: Counter = field(default_factory=Counter)
    sse_fix: list[int] = field(default_factory=list)
    sse_event: list[int] = field(default_factory=list)
    sse_errors: Counter = field(default_factory=Counter)


async def _get(client, ops: Operators, what: str, url: str, params: dict) -> None:
    start = time.perf_counter()
    try:
        r = await client.get(url, params=params)
    except httpx.HTTPError as exc:
        ops.errors[f"{what}: {type(exc).__name__}"] += 1
        return
    ops.statuses[r.status_code] += 1
    if r.status_code == 200:
        ops.latencies[what].append(time.perf_counter() - start)
    else:
        ops.errors[f"{what}: HTTP {r.status_code}"] += 1


async def operator(i: int, n: int, base: str, token: str, mission_id: int, stop_at: float,
                   ops: Operators) -> None:  # fmt: skip
    """One open dashboard until ``stop_at`` (perf_counter)."""
    headers = {"Authorization": f"Bearer {token}"}
    timeout = httpx.Timeout(60, read=120)
    counts = {"fix": 0, "event": 0}
    async with (
        httpx.AsyncClient(base_url=base, headers=headers, timeout=timeout) as client,
        httpx.AsyncClient(base_url=base, headers=headers, timeout=timeout) as live,
    ):
        reload_pending = asyncio.Event()

        async def events_reloader() -> None:
            while time.perf_counter() < stop_at:
                await reload_pending.wait()
                await asyncio.sleep(EVENTS_RELOAD_S)
                reload_pending.clear()
                await _get(client, ops, "events", f"{API}/events", {"open": "true", "limit": 1000})

        async def stream() -> None:
            tail = b""
            try:
                async with live.stream("GET", f"{API}/stream") as response:
                    if response.status_code != 200:
                        ops.sse_errors[f"HTTP {response.status_code}"] += 1
                        return
                    async for chunk in response.aiter_bytes():
                        data = tail + chunk
                        fixes, events = data.count(b"event: fix\n"), data.count(b"event: event\n")
                        # what straddled the previous chunk's end was counted then
                        counts["fix"] += fixes - tail.count(b"event: fix\n")
                        counts["event"] += events - tail.count(b"event: event\n")
                        if events:
                            reload_pending.set()
                        tail = data[-16:]
                        if time.perf_counter() >= stop_at:
                            return
            except httpx.HTTPError as exc:
                ops.sse_errors[type(exc).__name__] += 1

        async def poll() -> None:
            await asyncio.sleep(POLL_S * i / n)  # staggered, as pages opened at different times
            while time.perf_counter() < stop_at:
                due = time.perf_counter() + POLL_S
                await asyncio.gather(
                    _get(client, ops, "fleet", f"{API}/fleet", {"mission_id": mission_id}),
                    _get(client, ops, "events", f"{API}/events", {"open": "true", "limit": 1000}),
                )
                await asyncio.sleep(max(0.0, due - time.perf_counter()))

        tasks = [asyncio.create_task(c) for c in (stream(), poll(), events_reloader())]
        await asyncio.sleep(max(0.0, stop_at - time.perf_counter()))
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    ops.sse_fix.append(counts["fix"])
    ops.sse_event.append(counts["event"])


def _start_cluster(config: str, args) -> Cluster:
    if config == "sqlite":
        return Cluster(processes=1)
    if not args.database_url:
        raise SystemExit(
            f"--config {config} needs --database-url (or DRIFTNAV_TEST_POSTGRES_URL): a "
            "PostgreSQL server URL whose role may CREATE DATABASE"
        )
    processes = args.processes if config == "cluster" else 1
    return Cluster(processes=processes, server_url=args.database_url, proxy=config == "cluster")


def _wait_solved(base: str, token: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}) as c:
        while True:
            jobs = c.get(f"{API}/jobs").raise_for_status().json()
            if [j for j in jobs if j["status"] in ("failed", "dismissed")]:
                raise RuntimeError(f"demo jobs did not succeed: {jobs}")
            if jobs and all(j["status"] == "successful" for j in jobs):
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f"demo not solved after {timeout} s")
            time.sleep(0.5)


def run_config(config: str, args) -> dict:
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    with _start_cluster(config, args) as cluster:
        t0 = time.monotonic()
        cluster.wait_ready(args.startup_timeout)
        admin, reader, viewer = (cluster.token(r, n) for r, n in
                                 (("admin", "bench"), ("admin", "check"), ("viewer", "ops")))  # fmt: skip
        _wait_solved(cluster.base, admin, args.startup_timeout)
        log(f"[{config}] {cluster.processes} API process(es) at {cluster.base}, demo solved "
            f"in {time.monotonic() - t0:.0f} s")  # fmt: skip

        async def setup():
            headers = {"Authorization": f"Bearer {admin}"}
            async with httpx.AsyncClient(base_url=cluster.base, headers=headers, timeout=60) as c:
                missions = (await c.get(f"{API}/missions")).raise_for_status().json()
                return await register(c, args.drifters, 20), missions[0]["id"]

        drifters, mission_id = asyncio.run(setup())
        log(f"[{config}] {len(drifters)} drifters registered; {args.duration:g} s of load with "
            f"{args.operators} operators")  # fmt: skip
        ops = Operators()

        async def both():
            stop_at = time.perf_counter() + args.duration
            dashboards = [
                operator(i, args.operators, cluster.base, viewer, mission_id, stop_at, ops)
                for i in range(args.operators)
            ]
            cpu0 = cluster.cpu_s()
            results = await asyncio.gather(load(cluster.base, drifters, args, os.getpid()),
                                           *dashboards)  # fmt: skip
            run = results[0]
            run["server_cpu_s"] = cluster.cpu_s() - cpu0
            return run

        run = asyncio.run(both())
        log(f"[{config}] load done in {run['elapsed_s']:.0f} s; reading the fixes back")
        stored = asyncio.run(stored_seqs(cluster.base, reader, drifters))
        errors = cluster.errors()
        upstreams = dict(cluster.upstream_counts(f"{API}/telemetry")) if cluster.proxy else {}
    result = figures(_FigureArgs(args, config), drifters, run, stored, errors)
    result.update(config=config, processes=cluster.processes, operators=args.operators,
                  telemetry_per_upstream=upstreams)  # fmt: skip
    result["error_rate"] = round(result["failed_requests"] / max(1, result["requests"]), 6)
    for what, values in ops.latencies.items():
        p50, p99 = pct(values, (50, 99)) if values else (None, None)
        result[f"operator_{what}_requests"] = len(values)
        result[f"operator_{what}_p50_ms"], result[f"operator_{what}_p99_ms"] = p50, p99
    everything = ops.latencies["fleet"] + ops.latencies["events"]
    result["operator_p99_ms"] = pct(everything, (99,))[0] if everything else None
    result["operator_errors"] = dict(ops.errors)
    result["operator_statuses"] = {str(k): v for k, v in sorted(ops.statuses.items())}
    result["sse_fix_messages_per_operator"] = (
        [int(np.min(ops.sse_fix)), int(np.max(ops.sse_fix))] if ops.sse_fix else None
    )
    result["sse_event_messages_per_operator"] = (
        [int(np.min(ops.sse_event)), int(np.max(ops.sse_event))] if ops.sse_event else None
    )
    result["sse_errors"] = dict(ops.sse_errors)
    result["loadavg_after"] = os.getloadavg()
    result["zero_loss"] = (
        result["lost"] == 0 and result["stored_unacknowledged"] == 0
        and result["stored_twice"] == 0 and result["fixes_in_db"] == result["fixes_acknowledged"]
    )  # fmt: skip
    result.pop("series", None)
    return result


class _FigureArgs:
    """What ``ingest.figures`` reads from its arguments, for one configuration."""

    def __init__(self, args, config: str) -> None:
        self.database_url = args.database_url if config != "sqlite" else None
        self.drifters, self.batch, self.duration = args.drifters, args.batch, args.duration
        self.connections = args.connections


def text(r: dict) -> str:
    lines = [
        f"== {r['config']}: {r['processes']} API process(es), {r['database']}; {r['drifters']} "
        f"drifters × 1 fix / 2 s ({r['batch']} per request), {r['operators']} operators, "
        f"{r['duration_s']:g} s",
        f"  ingest     p50 {r['p50_ms']} ms  p99 {r['p99_ms']} ms  max {r['max_ms']} ms; "
        f"{r['requests']} requests, error rate {r['error_rate']:.2%} "
        f"(statuses {r['statuses']}{', errors ' + str(r['errors']) if r['errors'] else ''})",
        f"  fixes      offered {r['fixes_sent']} ({r['offered_fixes_per_s']}/s), acknowledged "
        f"{r['fixes_acknowledged']} ({r['achieved_fixes_per_s']}/s), stored {r['fixes_in_db']}: "
        f"lost {r['lost']} (acknowledged, not stored), twice {r['stored_twice']}, stored but "
        f"not acknowledged {r['stored_unacknowledged']} (replies given up on at the drain "
        f"deadline) -> {'stored == acknowledged' if r['zero_loss'] else 'stored != acknowledged'}; kept up: "
        f"{'yes' if r['kept_up'] else 'no'}; {r['elapsed_s']} s to the last reply",
        f"  operators  /fleet p50 {r['operator_fleet_p50_ms']} p99 {r['operator_fleet_p99_ms']} ms "
        f"({r['operator_fleet_requests']}), /events p50 {r['operator_events_p50_ms']} p99 "
        f"{r['operator_events_p99_ms']} ms ({r['operator_events_requests']}); all p99 "
        f"{r['operator_p99_ms']} ms; errors {r['operator_errors'] or 0}; SSE per operator: fix "
        f"{r['sse_fix_messages_per_operator']}, event {r['sse_event_messages_per_operator']} "
        f"(min, max){'; SSE errors ' + str(r['sse_errors']) if r['sse_errors'] else ''}",
        f"  CPU s      server {r['server_cpu_s']}, load generator {r['client_cpu_s']} "
        f"(of {r['cpus']} cores × {r['elapsed_s']} s); load average after "
        f"{', '.join(f'{x:.2f}' for x in r['loadavg_after'])}",
    ]
    if r["telemetry_per_upstream"]:
        lines.append(
            f"  nginx      telemetry requests per API process {r['telemetry_per_upstream']}"
        )
    for line, count in r["server_errors"].items():
        lines.append(f"  server error × {count}: {line}")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", action="append", choices=CONFIGS, help="default: all three")
    parser.add_argument("--duration", type=float, default=600, help="s of load (default 600)")
    parser.add_argument("--drifters", type=int, default=1000)
    parser.add_argument("--operators", type=int, default=20)
    parser.add_argument("--processes", type=int, default=3, help="API processes of 'cluster'")
    parser.add_argument("--batch", type=int, default=1, help="fixes per request (every 2K s)")
    parser.add_argument("--connections", type=int, default=100, help="drifters' connection pool")
    parser.add_argument("--timeout", type=float, default=60, help="s a request may take once sent")
    parser.add_argument("--drain-timeout", type=float, default=300, help="s for late replies")
    parser.add_argument("--startup-timeout", type=float, default=300, help="s for health + solves")
    parser.add_argument(
        "--database-url", default=os.environ.get("DRIFTNAV_TEST_POSTGRES_URL"),
        help="PostgreSQL server URL (a new database is made and dropped); "
        "default $DRIFTNAV_TEST_POSTGRES_URL",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    parser.add_argument(
        "--save", help="append each configuration's figures to this file (JSON lines)"
    )
    args = parser.parse_args()
    if min(args.drifters, args.batch, args.connections, args.processes) < 1 or args.duration <= 0:
        parser.error("--drifters, --batch, --connections, --processes and --duration must be > 0")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so the servers are still stopped
    results = []
    for config in args.config or CONFIGS:
        results.append(run_config(config, args))
        if args.save:
            with open(args.save, "a") as f:
                f.write(json.dumps(results[-1]) + "\n")
        if not args.json:
            print(text(results[-1]), flush=True)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(f"load generator and servers share this machine's {os.cpu_count()} cores")
    return 0 if all(r["zero_loss"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
