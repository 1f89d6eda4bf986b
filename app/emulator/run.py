"""Drive an emulated fleet against a running driftnav server (``driftnav emulate``).

Setup, over REST: read the mission (operator token), rebuild its current, register the
drifters (``<prefix><index>``) on their path choices, and let each drifter sync its manifest
and policy files with its own secret. Then the emulated clock runs ``speedup`` times the wall
clock; every ``fix_interval`` emulated seconds each drifter in the reach takes a fix, and each
drifter posts its outbox as DN1 lines at most once per ``post_interval`` wall seconds (the
drifters' first posts spread over the first interval), resending after failures. Policies are
re-synced every ``sync_interval`` emulated seconds with ``If-None-Match``. The run ends when
every drifter has left the reach or beached, or after ``duration`` emulated seconds, and the
outboxes are flushed (for at most ``flush_timeout`` wall seconds).

The clock: emulated time gains ``duration·(1 − 1/speedup)`` seconds on the wall clock over a
run, and the server rejects fixes more than 5 minutes ahead of its own clock. So the emulated
clock starts at ``now − duration·(1 − 1/speedup)`` (or at ``--start``, which must be no later),
and every fix time stays at or before the wall clock. A fleet that finishes before
``duration`` ends that much in the past: its last fixes are ``(duration − run)·(1 − 1/speedup)``
seconds old, and the server flags drifters silent for longer than its stale limit as stale.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import httpx
import numpy as np

from app.core.fixes import FixVerdict
from app.core.simulate import DISTURBANCES, FleetConfig
from app.emulator.client import (
    MAX_BATCH,
    Backoff,
    Device,
    Operator,
    parse_reply,
    refused,
    retry_delay,
)
from app.emulator.errors import EmulatorError
from app.emulator.fleet import Fleet, Tide, launch_line, mission_from_api
from app.telemetry import encode_line

__all__ = [
    "DrifterOutcome",
    "EmulatorOptions",
    "EmulatorReport",
    "emulate",
    "emulate_async",
    "latest_start",
]

PROGRESS_EVERY_S = 10.0
SETUP_CONCURRENCY = 8


def latest_start(now: float, duration: float, speedup: float) -> float:
    """The latest emulated start (UNIX seconds) that keeps every fix of a run of
    ``duration`` emulated seconds at or before the wall clock, starting at ``now``."""
    return now - duration * max(0.0, 1.0 - 1.0 / speedup)


def _positive(value: float, name: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise EmulatorError(f"{name} must be a finite number, got {value!r}")
    if not value > 0:
        raise EmulatorError(f"{name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class EmulatorOptions:
    """What to emulate and against which server.

    Attributes
    ----------
    url : str
        The server, e.g. ``http://127.0.0.1:8000``.
    token : str
        An operator token with the planner (or admin) role.
    mission : str
        Mission name or id.
    assignments : mapping of str to int
        Path choice → number of drifters.
    speedup : float
        Emulated seconds per wall second.
    fix_interval : float
        Emulated seconds between fixes (a multiple of 1 ms).
    seed : int
        Launch positions, disturbance, GPS noise and backoff jitter.
    duration : float
        Longest emulated run, s; also sets the clock's start (see the module notes).
    prefix : str
        Drifter names are ``prefix`` + a 3-digit index from 001.
    start : datetime, optional
        Emulated start time (timezone-aware); default the latest allowed.
    disturbance : one of :data:`~app.core.simulate.DISTURBANCES`
    post_interval : float
        Least wall time between two posts of one drifter, s.
    sync_interval : float
        Emulated seconds between manifest re-syncs.
    patience : float
        Wall seconds setup requests wait through an unavailable server.
    flush_timeout : float
        Wall seconds the outboxes are given to drain after the run.
    keep_lines : bool
        Keep every acknowledged DN1 line in the report (``DrifterOutcome.delivered``), to
        compare with what the server stored.
    """

    url: str
    token: str
    mission: str
    assignments: Mapping[str, int]
    speedup: float = 10.0
    fix_interval: float = 2.0
    seed: int = 0
    duration: float = 7200.0
    prefix: str = "emu-"
    start: datetime | None = None
    disturbance: str = "constant"
    post_interval: float = 1.0
    sync_interval: float = 1800.0
    patience: float = 60.0
    flush_timeout: float = 120.0
    keep_lines: bool = False

    def __post_init__(self) -> None:
        for name in ("speedup", "fix_interval", "duration", "post_interval", "sync_interval",
                     "patience", "flush_timeout"):  # fmt: skip
            _positive(getattr(self, name), name)
        if abs(self.fix_interval * 1000 - round(self.fix_interval * 1000)) > 1e-6:
            raise EmulatorError(
                f"fix_interval must be a whole number of ms, got {self.fix_interval}"
            )
        if self.fix_interval > self.duration:
            raise EmulatorError("fix_interval must not exceed duration")
        counts = dict(self.assignments)
        if not counts or any(not isinstance(c, int) or c < 0 for c in counts.values()):
            raise EmulatorError(f"assignments must give a count ≥ 0 per path choice: {counts}")
        if sum(counts.values()) == 0:
            raise EmulatorError("the fleet has no drifter")
        if sum(counts.values()) > 999:
            raise EmulatorError("at most 999 drifters (names carry a 3-digit index)")
        if len(self.prefix) + 3 > 64 or not self.prefix.isprintable():
            raise EmulatorError(
                f"prefix must be printable and at most 61 characters: {self.prefix!r}"
            )
        if self.disturbance not in DISTURBANCES:
            raise EmulatorError(f"disturbance must be one of {DISTURBANCES}: {self.disturbance!r}")
        if self.start is not None and self.start.utcoffset() is None:
            raise EmulatorError("start must be a timezone-aware time (e.g. 2024-05-01T02:00Z)")


@dataclass(frozen=True)
class DrifterOutcome:
    """One drifter after the run: where it got, and its fixes' fate."""

    name: str
    id: int
    path_choice: str
    branch: str | None
    beached: bool
    exited: bool
    recorded: int
    sent: int
    accepted: int
    duplicate: int
    rejected: int
    unsent: int
    posts: int
    failed_posts: int
    unavailable: int
    downloads: int
    not_modified: int
    delivered: tuple[str, ...] = ()
    """The acknowledged DN1 lines, in sending order (with ``keep_lines`` only)."""

    @property
    def acknowledged(self) -> int:
        """Fixes the server confirmed stored (accepted, or duplicate of a lost reply)."""
        return self.accepted + self.duplicate


@dataclass(frozen=True)
class EmulatorReport:
    """What a run did: the emulated span, the launch, each drifter's outcome."""

    mission: str
    launch: str
    start: datetime
    end: datetime
    wall_s: float
    drifters: list[DrifterOutcome]
    rejections: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Every recorded fix was acknowledged or rejected; none is left unsent."""
        return all(d.unsent == 0 for d in self.drifters)

    def summary(self) -> dict[str, Any]:
        """Per path choice: assigned, reached its own branch, beached, exited; fix counts."""
        per_branch = {}
        for choice in dict.fromkeys(d.path_choice for d in self.drifters):
            mine = [d for d in self.drifters if d.path_choice == choice]
            per_branch[choice] = {
                "assigned": len(mine),
                "reached": sum(d.branch == choice for d in mine),
                "beached": sum(d.beached for d in mine),
                "exited": sum(d.exited for d in mine),
            }
        keys = ("recorded", "sent", "acknowledged", *FixVerdict, "unsent")
        fixes = {k: sum(getattr(d, k) for d in self.drifters) for k in keys}
        links = ("posts", "failed_posts", "unavailable", "downloads", "not_modified")
        span = (self.end - self.start).total_seconds()
        return {
            "mission": self.mission,
            "launch": self.launch,
            "start": self.start.isoformat(),
            "end": self.end.isoformat(),
            "emulated_s": span,
            "wall_s": round(self.wall_s, 3),
            "branches": per_branch,
            "fixes": fixes,
            **{k: sum(getattr(d, k) for d in self.drifters) for k in links},
        }

    def text(self) -> str:
        s = self.summary()
        lines = [
            f"mission {s['mission']}: {len(self.drifters)} drifters, launch line from the "
            f"{s['launch']}",
            f"emulated {s['start']} → {s['end']} ({s['emulated_s']:.0f} s) in "
            f"{s['wall_s']:.1f} s wall",
            f"{'branch':<12}{'assigned':>9}{'reached':>9}{'beached':>9}{'exited':>9}",
        ]
        for name, b in s["branches"].items():
            lines.append(
                f"{name:<12}{b['assigned']:>9}{b['reached']:>9}{b['beached']:>9}{b['exited']:>9}"
            )
        f = s["fixes"]
        lines += [
            f"fixes: {f['recorded']} recorded, {f['sent']} sent, {f['acknowledged']} "
            f"acknowledged ({f[FixVerdict.ACCEPTED]} accepted, "
            f"{f[FixVerdict.DUPLICATE]} duplicate), {f[FixVerdict.REJECTED]} rejected, "
            f"{f['unsent']} unsent",
            f"posts: {s['posts']} ({s['failed_posts']} failed and retried, "
            f"{s['unavailable']} of them 503: database unavailable); policy files: "
            f"{s['downloads']} downloaded, {s['not_modified']} not modified (304)",
        ]
        lines += [f"rejected: {r}" for r in self.rejections]
        return "\n".join(lines)


def _stderr(message: str) -> None:
    print(f"driftnav emulate: {message}", file=sys.stderr, flush=True)


def emulate(options: EmulatorOptions, *, log: Callable[[str], None] = _stderr) -> EmulatorReport:
    """Run the emulated fleet to the end (see the module notes); raises EmulatorError."""
    return asyncio.run(emulate_async(options, log=log))


async def emulate_async(
    options: EmulatorOptions, *, log: Callable[[str], None] = _stderr
) -> EmulatorReport:
    """:func:`emulate` inside a running event loop."""
    began = time.monotonic()
    rng = random.Random(options.seed + 2)
    limits = httpx.Limits(max_connections=16, max_keepalive_connections=16)
    timeout = httpx.Timeout(15.0, connect=5.0)
    async with httpx.AsyncClient(base_url=options.url, timeout=timeout, limits=limits) as http:
        operator = Operator(http, options.token, patience_s=options.patience, rng=rng)
        api = await operator.mission(options.mission)
        mission = mission_from_api(api["mission"], api["regions"], api["choices"], api["windows"])
        unknown = sorted(set(options.assignments) - set(mission.path_choices))
        if unknown:
            raise EmulatorError(
                f"mission {mission.name!r} has no path choice {unknown}; it has "
                f"{sorted(mission.path_choices)}"
            )
        start = _start(options)
        tide = Tide(mission)
        line, source = launch_line(mission, tide.at(start))
        config = FleetConfig(
            assignments=dict(options.assignments),
            launch=line,
            a_max=mission.a_max,
            b_max=mission.b_max,
            disturbance=options.disturbance,
            seed=options.seed,
            fix_interval=options.fix_interval,
            dt=min(1.0, options.fix_interval),
            max_time=options.duration,
        )
        fleet = Fleet(mission, config)
        gate = asyncio.Semaphore(SETUP_CONCURRENCY)

        async def register(k: int, choice: str) -> Device:
            name = f"{options.prefix}{k + 1:03d}"
            async with gate:
                drifter_id, secret, reused = await operator.register(
                    name, api["mission"]["id"], choice
                )
            return Device(drifter_id, name, choice, secret, reused,
                          delivered=[] if options.keep_lines else None)  # fmt: skip

        devices = list(await asyncio.gather(*(register(k, p) for k, p in enumerate(fleet.paths))))
        reused = [d.name for d in devices if d.reused]
        if reused:
            log(f"re-keyed {len(reused)} drifters registered before ({reused[0]}…): their earlier "
                "fixes stay on the server; use a new --prefix for clean tracks")  # fmt: skip
        decoded: dict[str, Any] = {}

        async def sync(device: Device) -> None:
            async with gate:
                await device.sync(http, decoded, patience_s=options.patience, rng=rng)

        await asyncio.gather(*(sync(d) for d in devices))
        log(
            f"{len(devices)} drifters on {mission.name!r} ({dict(options.assignments)}), "
            f"{len(decoded)} policy files; emulating from "
            f"{datetime.fromtimestamp(start, UTC).isoformat()} at ×{options.speedup:g}"
        )
        run = _Run(options, http, devices, fleet, tide, start, rng, decoded, log)
        await run.go()
    return EmulatorReport(
        mission=mission.name,
        launch=source,
        start=datetime.fromtimestamp(start, UTC),
        end=datetime.fromtimestamp(run.last_fix, UTC),
        wall_s=time.monotonic() - began,
        drifters=[_outcome(d, fleet, k) for k, d in enumerate(devices)],
        rejections=[r for d in devices for r in d.rejections][:10],
    )


def _outcome(device: Device, fleet: Fleet, k: int) -> DrifterOutcome:
    counts = ("recorded", "sent", *FixVerdict, "posts", "failed_posts", "unavailable",
              "downloads", "not_modified")  # fmt: skip
    return DrifterOutcome(
        name=device.name,
        id=device.id,
        path_choice=device.path_choice,
        branch=fleet.branch[k],
        beached=bool(fleet.beached[k]),
        exited=bool(fleet.exited[k]),
        unsent=len(device.outbox),
        delivered=tuple(device.delivered or ()),
        **{key: getattr(device, key) for key in counts},
    )


def _start(options: EmulatorOptions) -> float:
    """The emulated clock's start, UNIX seconds (see the module notes)."""
    bound = latest_start(time.time(), options.duration, options.speedup)
    if options.start is None:
        return float(math.floor(bound))
    start = options.start.timestamp()
    if start > bound:
        raise EmulatorError(
            f"start {options.start.isoformat()} is too late: at ×{options.speedup:g} over "
            f"{options.duration:g} emulated seconds the fixes would run ahead of the server's "
            f"clock; start at or before {datetime.fromtimestamp(bound, UTC).isoformat()}"
        )
    return start


class _Run:
    """The running emulation: the clock and fleet, one uploader and re-sync per drifter."""

    def __init__(self, options, http, devices, fleet, tide, start, rng, decoded, log) -> None:
        self.options, self.http, self.devices = options, http, devices
        self.fleet, self.tide, self.start, self.decoded, self.log = fleet, tide, start, decoded, log
        self.rngs = [random.Random(rng.random()) for _ in devices]
        self.finished = asyncio.Event()
        self.flush_deadline = math.inf
        self.last_fix = start

    async def go(self) -> None:
        tasks = [asyncio.create_task(self._simulate())]
        n = len(self.devices)
        for k, device in enumerate(self.devices):
            offset = self.options.post_interval * k / n
            tasks.append(asyncio.create_task(self._upload(device, offset, Backoff(self.rngs[k]))))
            tasks.append(asyncio.create_task(self._resync(device, self.rngs[k])))
        try:
            await asyncio.gather(*tasks)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _pause(self, seconds: float) -> None:
        """Sleep ``seconds`` of wall time, or less if the run finishes meanwhile."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.finished.wait(), seconds)

    async def _simulate(self) -> None:
        options, fleet = self.options, self.fleet
        step, k = options.fix_interval, 0
        began = time.monotonic()
        report_at = began + PROGRESS_EVERY_S
        while k * step <= options.duration and fleet.running.any():
            ahead = k * step - (time.monotonic() - began) * options.speedup
            if ahead > 0:
                await asyncio.sleep(min(ahead / options.speedup, 0.25))
                continue
            t = self.start + k * step
            fixes = fleet.take_fixes(t, [d.policy_list for d in self.devices])
            for device, fix in zip(self.devices, fixes, strict=True):
                if fix is not None:
                    device.outbox.append(encode_line(fix))
                    device.recorded += 1
            self.last_fix = t
            fleet.advance(k * step, self.tide.flow_at(t + 0.5 * step))
            k += 1
            if time.monotonic() >= report_at:
                report_at += PROGRESS_EVERY_S
                self.log(self._progress(k * step))
            await asyncio.sleep(0)
        self.flush_deadline = time.monotonic() + options.flush_timeout
        self.finished.set()

    def _progress(self, elapsed: float) -> str:
        acknowledged = sum(d.accepted + d.duplicate for d in self.devices)
        recorded = sum(d.recorded for d in self.devices)
        waiting = sum(len(d.outbox) for d in self.devices)
        return (
            f"+{elapsed:.0f} s emulated: {int(self.fleet.running.sum())} drifting, "
            f"{int(np.sum(self.fleet.beached))} beached; {acknowledged}/{recorded} fixes "
            f"acknowledged, {waiting} waiting"
        )

    async def _upload(self, device: Device, offset: float, backoff: Backoff) -> None:
        await self._pause(offset)
        while True:
            if not device.outbox:
                if self.finished.is_set():
                    return
                await self._pause(self.options.post_interval)
                continue
            if time.monotonic() > self.flush_deadline:
                return
            batch = device.outbox[:MAX_BATCH]
            response = await device.post(self.http, batch)
            delay = retry_delay(response, backoff)
            if delay is not None:
                device.failed_posts += 1
                if response is not None and response.status_code == 503:
                    device.unavailable += 1
                await asyncio.sleep(min(delay, max(0.0, self.flush_deadline - time.monotonic())))
                continue
            if response.status_code != 200:
                raise refused(device, response)
            backoff.reset()
            device.acknowledge(parse_reply(response.text, len(batch)), batch)
            if not self.finished.is_set():
                await self._pause(self.options.post_interval)

    async def _resync(self, device: Device, rng: random.Random) -> None:
        while True:
            await self._pause(self.options.sync_interval / self.options.speedup)
            if self.finished.is_set():
                return
            try:
                await device.sync(self.http, self.decoded, patience_s=0.0, rng=rng)
            except EmulatorError:  # keep flying the policies held; try again next time
                device.sync_failures += 1
