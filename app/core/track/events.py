"""Fleet events: what an operator must know about one drifter, derived from its fixes.

The track is replayed in time order against the drifter's manifest (one decoded policy per
tidal window, the one in force at each fix chosen by
:func:`~app.core.onboard.selection.select_policy`). Regions are judged at the reported fix
positions, projected as the firmware does (:func:`~app.core.onboard.utm.utm_forward`):

- ``danger``: a fix in ``D = {V_shore ≤ shore_s} \\ L`` when the previous fix was not (the
  first fix counts if it is in D). Outside the policy grid counts as D, as on board; the
  detail says ``outside_grid``.
- ``beached``: a fix inside the grid but outside the safe set C, i.e. in ``T_shore``: the
  drifter is ashore and needs retrieving. Once per entry, at its first fix ashore, when the
  next fix is ashore too or there is none yet: a lone fix ashore between fixes in the water is
  GPS scatter of a drifter passing close to the bank (an emulated fleet with 2 m of GPS noise
  showed such single-fix "beachings" that never happened), and is withdrawn once the next fix
  shows the drifter afloat.
- ``target``: the first fix in ``L = {V_center ≤ center_s} ∩ C`` after a fix in D or a fix
  reported actuating outside L (since the previous ``target``).
- ``wrong_branch``: a fix inside the given polygon (the branch regions of the path choices the
  drifter was not assigned). Once per entry.
- ``policy_mismatch``: the fix's ``policy_sha`` is not a prefix of the SHA-256 of the policy
  served for the window in force. Once per run of mismatching fixes with the same hashes
  (fixes without a hash neither start nor end a run).
- ``mode_disagreement``: the reference :class:`~app.core.onboard.controller.Controller`, run
  through the fixes from ``drift`` at their times (its mode and held bearing carried across
  policy changes), ends a step in another mode than the drifter reported at that fix. Once
  per run, with the expected mode.
- ``stale``: the newest fix is more than ``stale_after_s`` older than ``now``.

Every event is keyed by ``(kind, t, seq)`` of its fix, which no later fix changes, so a store
can insert recomputed events idempotently.

A replay can be resumed (:func:`replay_events`): an event at a fix earlier than the newest
fix's time is final (it needs at most the next fix), so a :class:`ReplayCheckpoint` taken at
the first fix at that time lets the next replay start there, with the same events as a replay
of the whole track, as long as no fix ordered before the checkpoint arrived since.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import shapely

from app.core.errors import InvalidInput
from app.core.fixes import Fix
from app.core.onboard import (
    Bearing,
    Controller,
    Mode,
    OnboardPolicy,
    clock_kind,
    clock_value,
    select_policy,
)
from app.core.onboard.utm import utm_forward
from app.core.track.order import canonical_fixes, epoch_us, fix_key

__all__ = [
    "DEFAULT_STALE_AFTER_S",
    "EVENT_KINDS",
    "Event",
    "EventReplay",
    "ReplayCheckpoint",
    "ServedSha",
    "detect_events",
    "replay_events",
]

EVENT_KINDS = (
    "danger",
    "beached",
    "target",
    "wrong_branch",
    "policy_mismatch",
    "mode_disagreement",
    "stale",
)
"""Event kinds, in the order events at the same fix are listed."""

DEFAULT_STALE_AFTER_S = 600.0
"""A drifter silent for longer than this (10 minutes) is stale, s."""

ServedSha = Mapping[str, str] | Callable[[str], str | None]
"""Window name → hex SHA-256 of the policy file the manifest serves for it."""

_SHA256 = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True)
class Event:
    """Something about a drifter that needs attention, located at one of its fixes.

    Attributes
    ----------
    kind : str
        One of :data:`EVENT_KINDS`.
    t : datetime
        Time of the fix (UTC).
    fix_index : int
        Position of the fix in ``canonical_fixes`` order (shifts when earlier fixes arrive;
        use :attr:`key` to identify the event).
    detail : dict
        JSON-ready facts: always ``lon``, ``lat`` of the fix; ``window`` (policy in force)
        for the policy-based kinds; ``outside_grid`` (danger); ``reported`` and ``served``
        hashes (policy_mismatch); ``expected`` and ``reported`` modes (mode_disagreement);
        ``age_s`` and ``stale_after_s`` (stale).
    seq : int or None
        The fix's own sequence number.
    """

    kind: str
    t: datetime
    fix_index: int
    detail: dict[str, Any]
    seq: int | None = None

    @property
    def key(self) -> tuple[str, datetime, int | None]:
        """``(kind, t, seq)``: the same for the same event however often it is recomputed."""
        return self.kind, self.t, self.seq

    def __hash__(self) -> int:
        return hash(self.key)


@dataclass(frozen=True)
class ReplayCheckpoint:
    """Where a replay stands before the fix keyed ``key`` (``fix_key``: time, then seq):
    resume it with the fixes from that key on instead of the whole track.

    No fix before it shares its time, so the events of the fixes from ``key`` on are exactly
    those at times from ``key[0]`` on. Valid only while the drifter has exactly ``count``
    fixes ordered before ``key`` (a late one voids it), and only for the inputs it was made
    with (policies, wrong-branch area, served hashes, smoothing): the caller keys it by them.
    """

    key: tuple[datetime, int]
    count: int
    """Fixes ordered before ``key``, all replayed."""
    previous: Fix
    """The last of them: smoothing and beaching look one fix back."""
    was_danger: bool
    was_wrong: bool
    armed: bool
    reference: Mode
    disagreeing: Mode | None
    mismatch: tuple[str, str] | None
    held: Bearing | None
    """The reference controller's held bearing (:attr:`Controller.held`)."""


@dataclass(frozen=True)
class EventReplay:
    """What :func:`replay_events` found: ``events`` at the fixes it replayed (those from
    ``since.key`` on when resumed), and the checkpoint to resume from next time (None when
    every fix replayed is at the newest time and there was no checkpoint to start with)."""

    events: list[Event]
    checkpoint: ReplayCheckpoint | None


def detect_events(
    fixes: Iterable[Fix],
    *,
    policies: Sequence[OnboardPolicy],
    wrong_branch: shapely.Geometry | None = None,
    served_sha: ServedSha | None = None,
    now: datetime,
    stale_after_s: float = DEFAULT_STALE_AFTER_S,
    smooth: bool = True,
    tidal_epoch: float = 0.0,
) -> list[Event]:
    """Replay one drifter's track and list the events it raises.

    Parameters
    ----------
    fixes : iterable of Fix
        One drifter's fixes, any order, repeats allowed (see ``canonical_fixes``).
    policies : sequence of OnboardPolicy
        The drifter's manifest, one policy per tidal window, all valid by one kind: the one
        in force at a fix is chosen from its UTC time (:func:`~app.core.onboard.select_at`).
    wrong_branch : shapely geometry, optional
        WGS84 lon/lat area the drifter must not enter (boundary included).
    served_sha : mapping or callable, optional
        The hash the manifest serves per window: a mapping window name → 64 hex digits that
        covers every window of ``policies``, or a callable ``f(window) -> str | None`` (None:
        nothing served, do not check). Default: the hash of the policy in force itself.
    now : datetime
        Timezone-aware time the track is judged at (for ``stale``).
    stale_after_s : float
        Silence after which the drifter is stale, s, > 0.
    smooth : bool
        Feed the reference controller the 2-element moving average of each fix and the one
        before it (the first fix alone), as the paper's drifters and
        :mod:`app.core.simulate` do; False feeds it the raw fixes.
    tidal_epoch : float
        UNIX time (s) of tidal phase 0° of the mission's reference, for ``tidal_phase``
        policies (the manifest's ``tidal_reference``).

    Returns
    -------
    list of Event
        By fix in time order, then in :data:`EVENT_KINDS` order.

    Raises
    ------
    InvalidInput
        A fix is unusable, ``policies`` is empty or mixes validity kinds,
        ``served_sha`` misses a window or holds a malformed hash, ``wrong_branch`` is not a
        geometry, ``now`` is naive, or ``stale_after_s`` is not a positive number.
    """
    return replay_events(
        fixes, policies=policies, wrong_branch=wrong_branch, served_sha=served_sha, now=now,
        stale_after_s=stale_after_s, smooth=smooth, tidal_epoch=tidal_epoch,
    ).events  # fmt: skip


def replay_events(
    fixes: Iterable[Fix],
    *,
    policies: Sequence[OnboardPolicy],
    wrong_branch: shapely.Geometry | None = None,
    served_sha: ServedSha | None = None,
    now: datetime,
    stale_after_s: float = DEFAULT_STALE_AFTER_S,
    smooth: bool = True,
    since: ReplayCheckpoint | None = None,
    tidal_epoch: float = 0.0,
) -> EventReplay:
    """:func:`detect_events`, resumable: the events of the fixes replayed and a checkpoint.

    Parameters are those of :func:`detect_events`, and

    since : ReplayCheckpoint, optional
        Resume here: ``fixes`` are then the track's fixes from ``since.key`` on, and the
        events returned are those at them, with ``fix_index`` counted over the whole track.
        Resuming gives the events a replay of the whole track gives at those fixes.

    Raises
    ------
    InvalidInput
        As :func:`detect_events`, or a fix is ordered before ``since.key`` (the checkpoint
        no longer describes the track: replay it whole).
    """
    policies = _checked_policies(policies)
    served = _served(served_sha, policies)
    if wrong_branch is not None and not isinstance(wrong_branch, shapely.Geometry):
        raise InvalidInput(
            f"wrong_branch must be a shapely geometry in lon/lat, got {type(wrong_branch).__name__}"
        )
    if not isinstance(now, datetime) or now.utcoffset() is None:
        raise InvalidInput(f"now must be a timezone-aware datetime, got {now!r}")
    if (
        isinstance(stale_after_s, bool)
        or not isinstance(stale_after_s, int | float)
        or not (math.isfinite(stale_after_s) and stale_after_s > 0)
    ):
        raise InvalidInput(
            f"stale_after_s must be a finite number of seconds > 0, got {stale_after_s!r}"
        )
    if since is not None and not isinstance(since, ReplayCheckpoint):
        raise InvalidInput(f"since must be a ReplayCheckpoint, got {type(since).__name__}")
    new = canonical_fixes(fixes)
    if since is not None and new and fix_key(new[0]) < since.key:
        t, seq = fix_key(new[0])
        raise InvalidInput(
            f"the fix at {t.isoformat()} (seq {seq}) is ordered before the checkpoint "
            f"({since.key[0].isoformat()}, seq {since.key[1]}): replay the whole track"
        )
    if not new:
        return EventReplay([], since)
    # The fix before the first new one is replayed again for its position and shore state
    # (pure functions of it), never for events: index 0 of ``ordered`` when resuming.
    ordered = new if since is None else [since.previous, *new]
    first = 0 if since is None else 1
    offset = 0 if since is None else since.count - 1  # ordered[k] is fix k + offset

    seconds = (epoch_us(ordered) * 1e-6).tolist()
    kind = clock_kind(policies)
    in_force = [select_policy(policies, clock_value(kind, t, tidal_epoch), kind) for t in seconds]
    positions = {
        epsg: [utm_forward(f.lon, f.lat, epsg) for f in ordered]
        for epsg in {p.meta.grid.epsg for p in in_force}
    }
    controller = Controller(in_force[0])
    if wrong_branch is None:
        inside_branch = [False] * len(ordered)
    else:
        lon = [f.lon for f in ordered]
        lat = [f.lat for f in ordered]
        inside_branch = shapely.intersects_xy(wrong_branch, lon, lat).tolist()

    events: list[Event] = []

    def emit(kind: str, k: int, **detail: Any) -> None:
        fix = ordered[k]
        where = {"lon": fix.lon, "lat": fix.lat}
        events.append(Event(kind, fix.t, k + offset, {**where, **detail}, fix.seq))

    ashore = []
    for k, policy in enumerate(in_force):
        x, y = positions[policy.meta.grid.epsg][k]
        ashore.append(_in_grid(policy, x, y) and not policy.safe_at(x, y))

    if since is None:
        was_danger = was_wrong = armed = False
        reference, disagreeing, mismatch = Mode.DRIFT, None, None
    else:
        was_danger, was_wrong, armed = since.was_danger, since.was_wrong, since.armed
        reference, disagreeing, mismatch = since.reference, since.disagreeing, since.mismatch
        controller.held = since.held
    newest = ordered[-1].t
    checkpoint = since
    for k in range(first, len(ordered)):
        fix = ordered[k]
        if fix.t == newest and k > 0 and ordered[k - 1].t < newest:
            checkpoint = ReplayCheckpoint(
                key=fix_key(fix), count=k + offset, previous=ordered[k - 1],
                was_danger=was_danger, was_wrong=was_wrong, armed=armed,
                reference=reference, disagreeing=disagreeing, mismatch=mismatch,
                held=controller.held,
            )  # fmt: skip
        policy = in_force[k]
        window = policy.meta.window
        xy = positions[policy.meta.grid.epsg]
        x, y = xy[k]
        danger = policy.in_danger(x, y)
        target = policy.in_target(x, y)
        in_grid = _in_grid(policy, x, y)

        if danger and not was_danger:
            emit("danger", k, window=window, outside_grid=not in_grid)
        entering = ashore[k] and not (k > 0 and ashore[k - 1])
        if entering and (k + 1 == len(ordered) or ashore[k + 1]):
            emit("beached", k, window=window)
        if target:
            if armed:
                emit("target", k, window=window)
            armed = False
        else:
            armed = armed or danger or fix.mode == Mode.ACTUATE
        if inside_branch[k] and not was_wrong:
            emit("wrong_branch", k)
        if fix.policy_sha is not None:
            expected = served(policy)
            if expected is not None and not expected.startswith(fix.policy_sha):
                if mismatch != (fix.policy_sha, expected):
                    served_now = {"reported": fix.policy_sha, "served": expected}
                    emit("policy_mismatch", k, window=window, **served_now)
                mismatch = (fix.policy_sha, expected)
            elif expected is not None:
                mismatch = None
        if smooth and k > 0:
            (xp, yp) = xy[k - 1]
            x, y = 0.5 * (xp + x), 0.5 * (yp + y)
        controller.policy = policy
        reference, _ = controller.step((x, y), reference, t=seconds[k])
        if reference != fix.mode:
            if disagreeing != reference:
                modes = {"expected": str(reference), "reported": fix.mode}
                emit("mode_disagreement", k, window=window, **modes)
            disagreeing = reference
        else:
            disagreeing = None
        was_danger, was_wrong = danger, inside_branch[k]

    age = (now - ordered[-1].t).total_seconds()
    if age > stale_after_s:
        emit("stale", len(ordered) - 1, age_s=age, stale_after_s=float(stale_after_s))
    return EventReplay(events, checkpoint)


def _checked_policies(policies: object) -> list[OnboardPolicy]:
    if isinstance(policies, OnboardPolicy) or not isinstance(policies, Sequence):
        raise InvalidInput(
            f"policies must be a list of OnboardPolicy (the manifest), got {type(policies).__name__}"
        )
    if not policies:
        raise InvalidInput("policies is empty: the drifter's manifest needs at least one policy")
    for k, policy in enumerate(policies):
        if not isinstance(policy, OnboardPolicy):
            raise InvalidInput(f"policies[{k}] is a {type(policy).__name__}, not an OnboardPolicy")
    return list(policies)


def _served(
    served_sha: ServedSha | None, policies: list[OnboardPolicy]
) -> Callable[[OnboardPolicy], str | None]:
    """The hash served for the window of a policy, checked, or None when nothing is served."""
    if served_sha is None:
        return lambda policy: policy.id
    if isinstance(served_sha, Mapping):
        missing = sorted({p.meta.window for p in policies} - set(served_sha))
        if missing:
            raise InvalidInput(f"served_sha has no hash for window(s) {missing}")
        table = {w: _sha(served_sha[w], w) for w in {p.meta.window for p in policies}}
        return lambda policy: table[policy.meta.window]
    if callable(served_sha):
        cache: dict[str, str | None] = {}

        def lookup(policy: OnboardPolicy) -> str | None:
            window = policy.meta.window
            if window not in cache:
                sha = served_sha(window)
                cache[window] = None if sha is None else _sha(sha, window)
            return cache[window]

        return lookup
    raise InvalidInput(
        f"served_sha must be a mapping or a callable of the window name, got "
        f"{type(served_sha).__name__}"
    )


def _sha(value: object, window: str) -> str:
    if isinstance(value, str) and _SHA256.fullmatch(value.lower()):
        return value.lower()
    raise InvalidInput(
        f"served hash for window {window!r} must be 64 hex digits (SHA-256), got "
        f"{str(value)[:80]!r}"
    )


def _in_grid(policy: OnboardPolicy, x: float, y: float) -> bool:
    """Within the hull of the cell centres, where the policy knows C (as its lookups test)."""
    grid = policy.meta.grid
    return 0.0 <= (x - grid.x0) / grid.dx <= grid.nx - 1 and 0.0 <= (y - grid.y0) / grid.dy <= (
        grid.ny - 1
    )
