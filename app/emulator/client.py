"""The emulator's REST side: an operator registering drifters, and each drifter's own link.

Everything goes over the public API with httpx, as a field laptop and a GSM modem would:
the operator token reads the mission and registers the drifters; each drifter then uses only
its device secret to read its manifest, download its policy files (``If-None-Match`` with the
SHA-256 it holds, so a re-sync of unchanged files costs a 304) and post its fixes as DN1 lines.

A drifter's fixes wait in its outbox until the server acknowledges them. A connection
failure, a timeout, 429 or any 5xx (503 while the database is down) keeps them there and
retries after an exponential backoff (with jitter, at least the server's ``Retry-After``); a
resend after a lost reply is answered "duplicate", which the server stores nothing for.
"""

from __future__ import annotations

import asyncio
import hashlib
import random
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import httpx

from app.core.onboard import OnboardPolicy
from app.emulator.errors import EmulatorError

__all__ = [
    "API",
    "MAX_BATCH",
    "Backoff",
    "Device",
    "Operator",
    "TelemetryReply",
    "parse_reply",
    "refused",
    "retry_delay",
]

API = "/api/v1"
MAX_BATCH = 1000
"""Most DN1 lines in one post (about 60 kB), well under the server's 10 000 and body limit."""
RETRY_AFTER_CAP_S = 30.0


class Backoff:
    """Exponential backoff with jitter: ``first·2^k`` seconds up to ``cap``, ×[0.8, 1.2]."""

    def __init__(self, rng: random.Random, *, first: float = 0.5, cap: float = 8.0) -> None:
        self.rng, self.first, self.cap = rng, first, cap
        self.failures = 0

    def next(self, retry_after: float | None = None) -> float:
        """Seconds to wait before the next attempt (never less than ``retry_after``)."""
        delay = min(self.cap, self.first * 2**self.failures) * self.rng.uniform(0.8, 1.2)
        self.failures += 1
        return max(delay, min(retry_after or 0.0, RETRY_AFTER_CAP_S))

    def reset(self) -> None:
        self.failures = 0


def _retry_after(response: httpx.Response) -> float | None:
    try:
        return float(response.headers.get("retry-after", ""))
    except ValueError:
        return None


def _detail(response: httpx.Response) -> str:
    try:
        detail = response.json().get("detail", response.text)
    except (ValueError, AttributeError):
        detail = response.text
    return str(detail)[:300]


def _retryable(response: httpx.Response) -> bool:
    return response.status_code >= 500 or response.status_code == 429


async def _patient(
    http: httpx.AsyncClient,
    method: str,
    url: str,
    *,
    secret: str,
    patience_s: float,
    rng: random.Random,
    **kwargs: Any,
) -> httpx.Response:
    """``method url`` retried through connection failures and 5xx for up to ``patience_s``
    seconds; any other answer is returned for the caller to judge."""
    deadline = time.monotonic() + patience_s
    backoff = Backoff(rng)
    headers = {"Authorization": f"Bearer {secret}", **kwargs.pop("headers", {})}
    while True:
        try:
            response = await http.request(method, url, headers=headers, **kwargs)
        except httpx.TransportError as error:
            problem, delay = f"{type(error).__name__}: {error}".rstrip(": "), backoff.next()
        else:
            if not _retryable(response):
                return response
            problem = f"HTTP {response.status_code}: {_detail(response)}"
            delay = backoff.next(_retry_after(response))
        if time.monotonic() + delay > deadline:
            raise EmulatorError(
                f"{method} {url}: the server stayed unavailable for {patience_s:g} s ({problem})"
            )
        await asyncio.sleep(delay)


def _expect(response: httpx.Response, what: str, *codes: int) -> httpx.Response:
    if response.status_code not in codes:
        raise EmulatorError(f"{what}: HTTP {response.status_code}: {_detail(response)}")
    return response


class Operator:
    """The operator's side: read the mission, register (or re-key) the drifters."""

    def __init__(
        self, http: httpx.AsyncClient, token: str, *, patience_s: float, rng: random.Random
    ) -> None:
        self.http, self.token, self.patience_s, self.rng = http, token, patience_s, rng

    async def _call(self, method: str, path: str, what: str, *codes: int, **kwargs: Any):
        response = await _patient(
            self.http, method, API + path, secret=self.token, patience_s=self.patience_s,
            rng=self.rng, **kwargs,
        )  # fmt: skip
        if response.status_code in (401, 403):
            raise EmulatorError(
                f"{what}: the operator token was refused ({_detail(response)}); pass a planner "
                "or admin token with --token"
            )
        return _expect(response, what, *codes)

    async def mission(self, key: str) -> dict[str, Any]:
        """``{"mission", "regions", "choices", "windows"}`` of the mission named (or numbered)
        ``key``, as the API serves them."""
        missions = (await self._call("GET", "/missions", "listing missions", 200)).json()
        found = [m for m in missions if key in (m["name"], str(m["id"]))]
        if not found:
            known = sorted(m["name"] for m in missions)
            raise EmulatorError(f"the server has no mission {key!r}; it has {known}")
        mid = found[0]["id"]
        parts = {"mission": "", "regions": "/regions", "choices": "/path-choices",
                 "windows": "/windows"}  # fmt: skip
        out = {}
        for name, tail in parts.items():
            out[name] = (
                await self._call("GET", f"/missions/{mid}{tail}", f"mission {key!r}", 200)
            ).json()
        return out

    async def register(self, name: str, mission_id: int, path_choice: str) -> tuple[int, str, bool]:
        """``(id, device secret, reused)`` of drifter ``name`` on ``path_choice``: registered
        fresh, or, when the name is taken (409), re-keyed with a new secret and reassigned."""
        body = {"name": name, "mission_id": mission_id, "path_choice": path_choice}
        response = await self._call(
            "POST", "/drifters", f"registering {name!r}", 201, 409, json=body
        )
        if response.status_code == 201:
            created = response.json()
            return created["id"], created["token"], False
        drifters = (await self._call("GET", "/drifters", "listing drifters", 200)).json()
        drifter = next(d for d in drifters if d["name"] == name)
        if (drifter["mission_id"], drifter["path_choice"]) != (mission_id, path_choice):
            patch = {"mission_id": mission_id, "path_choice": path_choice}
            await self._call("PATCH", f"/drifters/{drifter['id']}", f"reassigning {name!r}", 200,
                             json=patch)  # fmt: skip
        secret = (await self._call("POST", f"/drifters/{drifter['id']}/token",
                                   f"re-keying {name!r}", 200)).json()["token"]  # fmt: skip
        return drifter["id"], secret, True


@dataclass(frozen=True)
class TelemetryReply:
    """The text reply to a DN1 post: counts, and the reason per rejected line index."""

    accepted: int
    duplicate: int
    rejected: dict[int, str]


def parse_reply(text: str, lines: int) -> TelemetryReply:
    """Read ``OK <accepted> <duplicate> <rejected>`` and the ``<index> <reason>`` lines.

    Raises
    ------
    EmulatorError
        The reply is not in that form, or its counts do not add up to ``lines``.
    """
    head, *rest = text.strip().splitlines() or [""]
    words = head.split()
    try:
        if words[0] != "OK" or len(words) != 4:
            raise ValueError
        accepted, duplicate, rejected = (int(w) for w in words[1:])
        reasons = {int(i): reason for i, _, reason in (r.partition(" ") for r in rest)}
    except (ValueError, IndexError):
        raise EmulatorError(f"unexpected telemetry reply {text[:200]!r}") from None
    if accepted + duplicate + rejected != lines or len(reasons) != rejected:
        raise EmulatorError(f"the telemetry reply {head!r} does not account for {lines} lines")
    return TelemetryReply(accepted, duplicate, reasons)


@dataclass(eq=False)
class Device:
    """One drifter's link: its secret, policies, outbox of DN1 lines, and what happened.

    ``policies`` maps window name → the decoded policy in force for it, in manifest order.
    Counters: ``recorded`` fixes taken; ``sent`` lines transmitted, resends included;
    ``accepted``/``duplicate``/``rejected`` per the server's replies (a fix is acknowledged
    once, as accepted or, if a reply was lost, duplicate); ``posts`` and ``failed_posts``,
    ``unavailable`` of those answered 503 (the database down; resent after ``Retry-After``);
    ``downloads`` (200) and ``not_modified`` (304) policy fetches; ``sync_failures``.
    ``delivered``, when a list, receives every acknowledged line (for audits and tests).
    """

    id: int
    name: str
    path_choice: str
    secret: str
    reused: bool = False
    policies: dict[str, OnboardPolicy] = field(default_factory=dict)
    outbox: list[str] = field(default_factory=list)
    recorded: int = 0
    sent: int = 0
    accepted: int = 0
    duplicate: int = 0
    rejected: int = 0
    posts: int = 0
    failed_posts: int = 0
    unavailable: int = 0
    downloads: int = 0
    not_modified: int = 0
    sync_failures: int = 0
    rejections: list[str] = field(default_factory=list)
    delivered: list[str] | None = None

    @property
    def policy_list(self) -> list[OnboardPolicy]:
        return list(self.policies.values())

    async def sync(
        self,
        http: httpx.AsyncClient,
        decoded: dict[str, OnboardPolicy],
        *,
        patience_s: float,
        rng: random.Random,
    ) -> None:
        """Read the manifest with the device secret and fetch each window's policy, sending
        ``If-None-Match`` with the SHA-256 held for that window.

        ``decoded`` caches policies by SHA-256 across drifters (the files of one path choice
        are identical; each drifter still downloads its own copy). Raises EmulatorError when
        the manifest lists no policy, or a file does not match its SHA-256.
        """
        url = f"{API}/drifters/{self.id}/manifest"
        call = {"secret": self.secret, "patience_s": patience_s, "rng": rng}
        manifest = _expect(await _patient(http, "GET", url, **call), f"{self.name}'s manifest", 200)
        entries = manifest.json()["policies"]
        if not entries:
            raise EmulatorError(
                f"drifter {self.name!r} has no policy yet for path choice {self.path_choice!r} "
                f"(windows without one: {manifest.json()['missing']}); wait for the solves"
            )
        held = {name: p.id for name, p in self.policies.items()}
        fresh: dict[str, OnboardPolicy] = {}
        for entry in entries:
            headers = (
                {"If-None-Match": f'"{held[entry["window"]]}"'} if entry["window"] in held else {}
            )
            response = await _patient(http, "GET", entry["url"], headers=headers, **call)
            what = f"{self.name}'s policy for window {entry['window']!r}"
            if _expect(response, what, 200, 304).status_code == 304:
                self.not_modified += 1
                fresh[entry["window"]] = self.policies[entry["window"]]
                continue
            self.downloads += 1
            data = response.content
            sha = hashlib.sha256(data).hexdigest()
            if sha != entry["sha256"]:
                raise EmulatorError(f"{what}: the file's SHA-256 {sha[:12]}… is not the manifest's")
            if sha not in decoded:
                decoded[sha] = OnboardPolicy.decode(data)
            fresh[entry["window"]] = decoded[sha]
        self.policies = fresh

    async def post(self, http: httpx.AsyncClient, lines: Sequence[str]) -> httpx.Response | None:
        """Post ``lines``; the reply, or None when the server could not be reached."""
        self.posts += 1
        self.sent += len(lines)
        headers = {"Authorization": f"Bearer {self.secret}", "Content-Type": "text/plain"}
        body = ("\n".join(lines) + "\n").encode("ascii")
        try:
            return await http.post(f"{API}/telemetry", content=body, headers=headers)
        except httpx.TransportError:
            return None

    def acknowledge(self, reply: TelemetryReply, lines: Sequence[str]) -> None:
        """Count a reply to ``lines`` (the first ones of the outbox) and drop them."""
        self.accepted += reply.accepted
        self.duplicate += reply.duplicate
        self.rejected += len(reply.rejected)
        for index, reason in sorted(reply.rejected.items())[: 5 - len(self.rejections)]:
            self.rejections.append(f"{lines[index]}: {reason}")
        if self.delivered is not None:
            self.delivered += [line for k, line in enumerate(lines) if k not in reply.rejected]
        del self.outbox[: len(lines)]


def retry_delay(response: httpx.Response | None, backoff: Backoff) -> float | None:
    """Seconds to wait before resending, or None when ``response`` settled the batch."""
    if response is None:
        return backoff.next()
    if _retryable(response):
        return backoff.next(_retry_after(response))
    return None


def refused(device: Device, response: httpx.Response) -> EmulatorError:
    """The error for a telemetry post the server refused outright (4xx)."""
    return EmulatorError(
        f"drifter {device.name!r}: the server refused its fixes with HTTP "
        f"{response.status_code}: {_detail(response)}"
    )
