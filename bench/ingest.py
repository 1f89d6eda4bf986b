"""Sustained telemetry ingest: a real ``driftnav serve`` and N emulated GSM drifters on loopback.

Usage: ``.venv/bin/python bench/ingest.py [--drifters 1000] [--duration 60] [--batch 1]
[--connections 100] [--json] [--database-url postgresql+psycopg://user:pw@127.0.0.1:5432/any]``.

Starts ``driftnav serve --local-admin`` on a temporary data directory and a free loopback port
(SQLite, or a new database made on ``--database-url``'s server and dropped afterwards), waits
for the demo mission's solves (so no solver competes for the cores), registers ``--drifters``
drifters on the demo mission (path choices ``main`` / ``side`` alternately), then lets each
post one fix every 2 s for ``--duration`` seconds: ``POST /api/v1/telemetry`` with its bearer
device secret and ``--batch`` DN1 lines (``text/plain``; one line per request is the GSM case;
``--batch K`` sends K fixes every 2K s). Drifter i starts i/N of a period late, so the offered
load is even: N / 2 fixes/s in N / (2K) requests/s.

The schedule is open-loop: each request is sent at its time whatever became of the earlier
ones, through a pool of ``--connections`` keep-alive HTTP/1.1 connections (a request waits for
a free one in a FIFO queue). Latency is from a request's *scheduled* time to its reply, so
queueing in the client's pool and in the server shows as latency; the client's own lag (send
start − scheduled) is reported apart, to tell a slow client from a slow server.

Afterwards every drifter's stored fixes are read back (``GET /api/v1/drifters/{id}/fixes``) and
compared by sequence number with what the replies acknowledged (``OK <accepted> <duplicate>
<rejected>``: accepted + duplicate): an acknowledged fix missing from the database is lost.
Exits 1 if a fix was lost, the database holds a fix that was never acknowledged (a request cut
by a timeout), any request failed (5xx, other non-200, transport error, unfinished), a fix was
rejected, or the server logged a traceback. Whether the server *kept up* (achieved ≥ 98 % of
offered and p99 ≤ the interval between a drifter's requests) is printed, not a failure. Replies
are awaited up to ``--drain-timeout`` s after the schedule ends, so an overloaded server's
backlog is still answered and checked. Client and server share this machine's cores, so the
figures are a lower bound of what the server alone can do; the server's and the client's CPU
seconds show how the cores were split.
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
from datetime import UTC, datetime, timedelta

import httpx
import numpy as np
from _server import API, Server, tree_cpu_s, wait_solved

from app.core.fixes import Fix
from app.core.scenarios import DEMO
from app.telemetry import encode_line

FIX_INTERVAL_S = 2.0
STEP_M = 2.0  # metres a drifter moves between fixes (south, down the demo's approach reach)
M_PER_DEG_LAT = 111_320.0
WINDOW_S = 10.0  # width of the latency/throughput time series buckets


@dataclass
class Drifter:
    """One emulated drifter: its id and device secret, where it starts, the fixes it sent and
    the ones the server acknowledged (by sequence number)."""

    id: int
    secret: str
    lon: float
    lat: float
    sent: set[int] = field(default_factory=set)
    acked: set[int] = field(default_factory=set)

    def fix(self, seq: int, t: datetime) -> Fix:
        return Fix(
            t=t,
            lat=self.lat - seq * STEP_M / M_PER_DEG_LAT,
            lon=self.lon,
            mode="actuate" if (seq // 15) % 4 == 3 else "drift",  # 30 s actuated every 2 min
            seq=seq,
            battery_v=round(12.6 - seq * 1e-4, 3),
            hdop=0.9,
            sats=9,
        )


@dataclass
class Tally:
    """What the load phase measured; times in s from the schedule's start."""

    latencies: list[float] = field(default_factory=list)  # scheduled → reply, 200 only
    lags: list[float] = field(default_factory=list)  # scheduled → send start, every request
    done_at: list[float] = field(default_factory=list)  # reply time of each 200
    acked_per_reply: list[int] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)
    errors: Counter = field(default_factory=Counter)
    reasons: Counter = field(default_factory=Counter)
    requests: int = 0
    fixes_sent: int = 0
    accepted: int = 0
    duplicate: int = 0
    rejected: int = 0


def pct(values, qs=(50, 90, 99)) -> list[float]:
    a = np.asarray(values) * 1e3
    return [round(float(x), 1) for x in np.percentile(a, qs)] if a.size else [float("nan")] * 3


async def register(client: httpx.AsyncClient, n: int, concurrency: int) -> list[Drifter]:
    """Register ``n`` drifters on the demo mission, alternately on its two path choices, spread
    along the demo's launch line."""
    missions = (await client.get(f"{API}/missions")).raise_for_status().json()
    (mission,) = [m for m in missions if m["name"] == "demo"]
    (lon0, lat0), (lon1, lat1) = DEMO.launch["geometry"]["coordinates"]
    slots = asyncio.Semaphore(concurrency)

    async def one(i: int) -> Drifter:
        body = {
            "name": f"bench-{i:05d}",
            "mission_id": mission["id"],
            "path_choice": ("main", "side")[i % 2],
        }
        async with slots:
            r = (await client.post(f"{API}/drifters", json=body)).raise_for_status().json()
        f = (i + 0.5) / n
        return Drifter(r["id"], r["token"], lon0 + f * (lon1 - lon0), lat0 + f * (lat1 - lat0))

    return list(await asyncio.gather(*(one(i) for i in range(n))))


def parse_reply(text: str, batch: list[int]) -> tuple[int, int, list[tuple[int, str]]]:
    """``(accepted, duplicate, [(index, reason), …])`` from ``OK <a> <d> <r>`` + reject lines."""
    head, *rest = text.strip().splitlines()
    word, *counts = head.split()
    if word != "OK" or len(counts) != 3:
        raise ValueError(f"unexpected reply {head!r}")
    accepted, duplicate, rejected = map(int, counts)
    rejects = [(int(i), reason) for i, _, reason in (line.partition(" ") for line in rest)]
    if accepted + duplicate + rejected != len(batch) or len(rejects) != rejected:
        raise ValueError(f"reply {head!r} does not add up to {len(batch)} fixes")
    return accepted, duplicate, rejects


async def post(
    free: asyncio.Queue,
    tally: Tally,
    drifter: Drifter,
    seqs: list[int],
    due: float,
    t0: float,
    wall0: datetime,
) -> None:
    """Send one request due ``due`` s after ``t0``: fix ``k`` of the batch was taken
    ``(len - 1 - k) × 2 s`` before that."""
    tally.lags.append(time.perf_counter() - t0 - due)
    last = seqs[-1]
    body = "\n".join(
        encode_line(drifter.fix(s, wall0 + timedelta(seconds=due - (last - s) * FIX_INTERVAL_S)))
        for s in seqs
    )
    drifter.sent.update(seqs)
    tally.requests += 1
    tally.fixes_sent += len(seqs)
    headers = {"Authorization": f"Bearer {drifter.secret}", "Content-Type": "text/plain"}
    try:
        client = await free.get()
        try:
            r = await client.post(f"{API}/telemetry", content=body, headers=headers)
        finally:
            free.put_nowait(client)
    except httpx.HTTPError as exc:
        tally.errors[type(exc).__name__] += 1
        return
    except asyncio.CancelledError:
        tally.errors["unfinished at the drain deadline"] += 1
        raise
    done = time.perf_counter() - t0
    tally.statuses[r.status_code] += 1
    if r.status_code != 200:
        return
    try:
        accepted, duplicate, rejects = parse_reply(r.text, seqs)
    except ValueError as exc:
        tally.errors[str(exc)[:80]] += 1
        return
    refused = {i for i, _ in rejects}
    acked = [s for i, s in enumerate(seqs) if i not in refused]
    drifter.acked.update(acked)
    tally.accepted += accepted
    tally.duplicate += duplicate
    tally.rejected += len(rejects)
    tally.reasons.update(reason for _, reason in rejects)
    tally.latencies.append(done - due)
    tally.done_at.append(done)
    tally.acked_per_reply.append(len(acked))


async def load(base: str, drifters: list[Drifter], args, pid: int) -> dict:
    """The open-loop schedule, then the drain; returns the load-phase figures."""
    n, k = len(drifters), args.batch
    period = k * FIX_INTERVAL_S
    tally = Tally()
    # One single-connection client per connection, handed out in FIFO order: one pooled
    # AsyncClient checks every connection on every request (several ms at 100 connections).
    limits = httpx.Limits(max_connections=1, max_keepalive_connections=1, keepalive_expiry=None)
    free: asyncio.Queue[httpx.AsyncClient] = asyncio.Queue()
    for _ in range(args.connections):
        free.put_nowait(
            httpx.AsyncClient(base_url=base, limits=limits, timeout=args.timeout, http1=True)
        )
    try:
        tasks: set[asyncio.Task] = set()
        cpu0, server0 = time.process_time(), tree_cpu_s(pid)
        wall0, t0 = datetime.now(UTC), time.perf_counter()
        j = 0
        while j * period < args.duration:
            for i, drifter in enumerate(drifters):
                due = j * period + i * period / n
                if due >= args.duration:
                    break
                wait = due - (time.perf_counter() - t0)
                if wait > 0:
                    await asyncio.sleep(wait)
                seqs = list(range(j * k, (j + 1) * k))
                task = asyncio.create_task(post(free, tally, drifter, seqs, due, t0, wall0))
                tasks.add(task)
                task.add_done_callback(tasks.discard)
            j += 1
        scheduled_s = time.perf_counter() - t0
        if tasks:
            _, pending = await asyncio.wait(set(tasks), timeout=args.drain_timeout)
            for task in pending:
                task.cancel()
            await asyncio.gather(*pending, return_exceptions=True)
        elapsed = time.perf_counter() - t0
        server_cpu = tree_cpu_s(pid) - server0
        client_cpu = time.process_time() - cpu0
    finally:
        while not free.empty():
            await free.get_nowait().aclose()
    return {"tally": tally, "scheduled_s": scheduled_s, "elapsed_s": elapsed,
            "server_cpu_s": server_cpu, "client_cpu_s": client_cpu}  # fmt: skip


async def stored_seqs(base: str, token: str, drifters: list[Drifter]) -> list[list[int]]:
    """Every drifter's stored fixes' sequence numbers, read through the API."""
    headers = {"Authorization": f"Bearer {token}"}
    slots = asyncio.Semaphore(20)
    async with httpx.AsyncClient(base_url=base, headers=headers, timeout=120) as client:

        async def one(d: Drifter) -> list[int]:
            async with slots:
                r = await client.get(f"{API}/drifters/{d.id}/fixes", params={"limit": 100_000})
            return [f["seq"] for f in r.raise_for_status().json()]

        return list(await asyncio.gather(*(one(d) for d in drifters)))


def series(tally: Tally, elapsed: float) -> list[dict]:
    """Per ``WINDOW_S`` of reply time: replies, fixes acknowledged per s, latency p50/p99."""
    done = np.asarray(tally.done_at)
    lat = np.asarray(tally.latencies)
    acked = np.asarray(tally.acked_per_reply)
    out = []
    for start in np.arange(0.0, max(elapsed, WINDOW_S), WINDOW_S):
        inside = (done >= start) & (done < start + WINDOW_S)
        width = min(WINDOW_S, elapsed - start) if elapsed > start else WINDOW_S
        p50, p99 = pct(lat[inside], (50, 99)) if inside.any() else (None, None)
        out.append({"from_s": float(start), "replies": int(inside.sum()),
                    "fixes_per_s": round(float(acked[inside].sum()) / width, 1),
                    "p50_ms": p50, "p99_ms": p99})  # fmt: skip
    return out


def figures(args, drifters: list[Drifter], run: dict, stored: list[list[int]], errors) -> dict:
    tally: Tally = run["tally"]
    acked = sum(len(d.acked) for d in drifters)
    in_db = sum(len(s) for s in stored)
    lost = sum(len(d.acked - set(s)) for d, s in zip(drifters, stored, strict=True))
    unacked = sum(len((set(s) & d.sent) - d.acked) for d, s in zip(drifters, stored, strict=True))
    foreign = sum(len(set(s) - d.sent) for d, s in zip(drifters, stored, strict=True))
    doubled = sum(len(s) - len(set(s)) for s in stored)
    lat = tally.latencies
    p50, p90, p99 = pct(lat)
    lag50, lag99 = pct(tally.lags, (50, 99))
    failed_requests = tally.requests - len(lat)  # not answered 200 with a reply that adds up
    result = {
        "database": "postgresql" if args.database_url else "sqlite",
        "drifters": args.drifters,
        "batch": args.batch,
        "duration_s": args.duration,
        "connections": args.connections,
        "cpus": os.cpu_count(),
        "offered_fixes_per_s": round(tally.fixes_sent / args.duration, 1),
        "offered_requests_per_s": round(tally.requests / args.duration, 1),
        "achieved_fixes_per_s": round(acked / max(run["elapsed_s"], args.duration), 1),
        "requests": tally.requests,
        "replies_200": tally.statuses[200],
        "failed_requests": failed_requests,
        "fixes_sent": tally.fixes_sent,
        "accepted": tally.accepted,
        "duplicate": tally.duplicate,
        "rejected": tally.rejected,
        "fixes_acknowledged": acked,
        "fixes_in_db": in_db,
        "lost": lost,
        "stored_unacknowledged": unacked,
        "stored_never_sent": foreign,
        "stored_twice": doubled,
        "p50_ms": p50,
        "p90_ms": p90,
        "p99_ms": p99,
        "max_ms": round(max(lat) * 1e3, 1) if lat else float("nan"),
        "client_lag_p50_ms": lag50,
        "client_lag_p99_ms": lag99,
        "scheduled_s": round(run["scheduled_s"], 2),
        "elapsed_s": round(run["elapsed_s"], 2),
        "server_cpu_s": round(run["server_cpu_s"], 1),
        "client_cpu_s": round(run["client_cpu_s"], 1),
        "statuses": {str(k): v for k, v in sorted(tally.statuses.items())},
        "errors": dict(tally.errors),
        "reject_reasons": dict(tally.reasons.most_common(10)),
        "server_errors": dict(errors),
        "series": series(tally, run["elapsed_s"]),
    }
    # kept up: (nearly) every offered fix acknowledged within the schedule, and 99 % of the
    # replies back before the drifter's next request is due
    result["kept_up"] = bool(
        result["achieved_fixes_per_s"] >= 0.98 * result["offered_fixes_per_s"]
        and p99 <= args.batch * FIX_INTERVAL_S * 1e3
    )
    server_5xx = sum(v for k, v in tally.statuses.items() if k >= 500)
    result["ok"] = (
        lost == 0 and unacked == 0 and foreign == 0 and doubled == 0 and in_db == acked
        and failed_requests == 0 and server_5xx == 0 and tally.rejected == 0
        and not tally.errors and not errors
    )  # fmt: skip
    return result


def report(r: dict) -> str:
    per_request = "1 fix per request" if r["batch"] == 1 else f"{r['batch']} fixes per request"
    ratio = r["achieved_fixes_per_s"] / r["offered_fixes_per_s"] if r["offered_fixes_per_s"] else 0
    rows = [
        ("offered", f"{r['offered_fixes_per_s']} fixes/s in {r['offered_requests_per_s']} req/s"),
        ("achieved", f"{r['achieved_fixes_per_s']} fixes/s ({ratio:.0%} of offered; "
                     f"{r['elapsed_s']} s to the last reply)"),
        ("latency ms", f"p50 {r['p50_ms']}  p90 {r['p90_ms']}  p99 {r['p99_ms']}  "
                       f"max {r['max_ms']}  (scheduled time → reply)"),
        ("client lag ms", f"p50 {r['client_lag_p50_ms']}  p99 {r['client_lag_p99_ms']}  "
                          "(scheduled time → send start)"),
        ("requests", f"{r['requests']} sent, statuses "
                     + (" ".join(f"{k}:{v}" for k, v in r["statuses"].items()) or "none")
                     + (f", errors {r['errors']}" if r["errors"] else "")),
        ("fixes", f"{r['fixes_sent']} sent: {r['accepted']} accepted, {r['duplicate']} "
                  f"duplicate, {r['rejected']} rejected"),
        ("zero loss", f"{r['fixes_in_db']} in the database vs {r['fixes_acknowledged']} "
                      f"acknowledged: {r['lost']} lost, {r['stored_unacknowledged']} stored "
                      f"unacknowledged, {r['stored_never_sent']} never sent, "
                      f"{r['stored_twice']} twice"),
        ("kept up", "yes" if r["kept_up"] else "NO: achieved < 98 % of offered or p99 > the "
                    "interval between a drifter's requests"),
        ("CPU s", f"server {r['server_cpu_s']}, client {r['client_cpu_s']} "
                  f"(of {r['cpus']} × {r['elapsed_s']} s)"),
    ]  # fmt: skip
    width = max(len(k) for k, _ in rows)
    lines = [f"{k.rjust(width)}  {v}" for k, v in rows]
    lines.append(f"{'per 10 s'.rjust(width)}  replies  fixes/s  p50 ms  p99 ms")
    for w in r["series"]:
        p50, p99 = ("—" if w[q] is None else w[q] for q in ("p50_ms", "p99_ms"))
        start = f"{w['from_s']:g} s"
        lines.append(
            f"{start.rjust(width)}  {w['replies']:7d}  {w['fixes_per_s']:7.1f}  {p50:>6}  {p99:>6}"
        )
    head = (
        f"{r['drifters']} drifters, {per_request} every {r['batch'] * FIX_INTERVAL_S:g} s, "
        f"{r['duration_s']:g} s, open loop; {r['database']}; pool of {r['connections']} "
        "keep-alive HTTP/1.1 connections"
    )
    return "\n".join([head, *lines])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drifters", type=int, default=1000, help="emulated drifters")
    parser.add_argument("--duration", type=float, default=60, help="s of load (600: hardening)")
    parser.add_argument("--batch", type=int, default=1, help="fixes per request (every 2K s)")
    parser.add_argument("--connections", type=int, default=100, help="client connection pool")
    parser.add_argument("--timeout", type=float, default=60, help="s a request may take once sent")
    parser.add_argument(
        "--drain-timeout", type=float, default=300, help="s to wait for replies after the schedule"
    )
    parser.add_argument(
        "--database-url",
        help="a PostgreSQL server URL with a role that may CREATE DATABASE; "
        "a new database is made on it and dropped afterwards (default: SQLite)",
    )
    parser.add_argument("--startup-timeout", type=float, default=180, help="s for health + jobs")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args()
    if min(args.drifters, args.batch, args.connections) < 1 or args.duration <= 0:
        parser.error("--drifters, --batch, --connections and --duration must be positive")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so the server is still stopped

    with Server(args.database_url) as server:
        print(f"driftnav serve on {server.base} (data in {server.tmp})", file=sys.stderr)
        start = time.monotonic()
        token = server.wait_ready(args.startup_timeout)
        headers = {"Authorization": f"Bearer {token}"}
        with httpx.Client(base_url=server.base, headers=headers, timeout=30) as client:
            wait_solved(client, args.startup_timeout)
        print(f"  demo solved, {time.monotonic() - start:.1f} s", file=sys.stderr)

        async def register_all() -> list[Drifter]:
            async with httpx.AsyncClient(base_url=server.base, headers=headers, timeout=60) as c:
                return await register(c, args.drifters, 20)

        drifters = asyncio.run(register_all())
        print(
            f"  {len(drifters)} drifters registered; load for {args.duration:g} s", file=sys.stderr
        )
        run = asyncio.run(load(server.base, drifters, args, server.proc.pid))
        print(f"  load done, {run['elapsed_s']:.1f} s; reading the fixes back", file=sys.stderr)
        stored = asyncio.run(stored_seqs(server.base, token, drifters))
        errors = server.errors()
    result = figures(args, drifters, run, stored, errors)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(report(result))
        print(
            f"client and server share this machine's {os.cpu_count()} cores: the figures are a "
            "lower bound of what the server alone can do"
        )
        for line, count in errors.items():
            print(f"server error × {count}: {line}")
        print("all checks passed" if result["ok"] else "FAILED (see above)")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
