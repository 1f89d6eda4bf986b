"""Telemetry fixes: what a drifter reports over GSM, checked the same way whatever the protocol.

Every decoder (JSON batch, compact lines, NMEA, OsmAnd) produces :class:`Fix` values or
:class:`Rejected` entries; :func:`check_fix` is the one place that says what a storable fix is.
Positions are WGS84 degrees, times timezone-aware UTC, battery volts, HDOP dimensionless.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from datetime import UTC, datetime, timedelta
from enum import StrEnum

__all__ = [
    "EARLIEST",
    "FUTURE_TOLERANCE",
    "MODES",
    "Fix",
    "FixVerdict",
    "Rejected",
    "check_fix",
]

MODES = ("drift", "actuate")
"""Controller modes, as the on-board automaton names them (:class:`~app.core.onboard.Mode`)."""

EARLIEST = datetime(2010, 1, 1, tzinfo=UTC)
"""Fixes before this are a GPS receiver without a time fix (1970, 1980, week rollovers)."""

FUTURE_TOLERANCE = timedelta(minutes=5)
"""How far ahead of the server's clock a fix may be (the drifter's clock drifts a little)."""

_SHA = re.compile(r"[0-9a-f]{8,64}")
MAX_SEQ = 2**63 - 1


@dataclass(frozen=True)
class Fix:
    """One GPS fix and the controller's state at that moment.

    Attributes
    ----------
    t : datetime
        Fix time (GPS time, UTC, timezone-aware), to the microsecond.
    lat, lon : float
        WGS84 degrees.
    mode : {"drift", "actuate"}
        Controller mode at the fix.
    seq : int, optional
        The drifter's own message counter; with ``t`` it identifies the fix.
    policy_sha : str, optional
        Lower-case hex prefix (8–64 characters) of the SHA-256 of the policy in force.
    battery_v : float, optional
        Battery voltage, V.
    hdop : float, optional
        Horizontal dilution of precision.
    sats : int, optional
        Satellites used.
    """

    t: datetime
    lat: float
    lon: float
    mode: str
    seq: int | None = None
    policy_sha: str | None = None
    battery_v: float | None = None
    hdop: float | None = None
    sats: int | None = None


class FixVerdict(StrEnum):
    """What the server answers for each item of a telemetry request, in this order."""

    ACCEPTED = "accepted"
    DUPLICATE = "duplicate"
    REJECTED = "rejected"


@dataclass(frozen=True)
class Rejected:
    """An input item that is not a storable fix: ``index`` in the request, and why."""

    index: int
    reason: str


def _finite(value: object, name: str, low: float, high: float) -> str | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"{name} must be a number, got {type(value).__name__}"
    if not math.isfinite(value):
        return f"{name} must be finite, got {value!r}"
    if not low <= value <= high:
        return f"{name} {value!r} is outside [{low:g}, {high:g}]"
    return None


def check_fix(fix: Fix, now: datetime) -> Fix | str:
    """``fix`` normalised (UTC time, floats), or the reason it cannot be stored.

    Rejected: non-finite or out-of-range coordinates, (0, 0) (a receiver's no-fix default), a
    time before :data:`EARLIEST` or more than :data:`FUTURE_TOLERANCE` ahead of ``now``, an
    unknown mode, a malformed policy hash, negative or absurd battery/HDOP/satellite values.
    """
    for value, name, low, high in ((fix.lat, "lat", -90.0, 90.0), (fix.lon, "lon", -180.0, 180.0)):
        problem = _finite(value, name, low, high)
        if problem:
            return problem
    if fix.lat == 0 and fix.lon == 0:
        return "position (0, 0) is a receiver without a fix"
    if not isinstance(fix.t, datetime) or fix.t.utcoffset() is None:
        return "time must be a timezone-aware UTC time"
    t = fix.t.astimezone(UTC)
    if t < EARLIEST:
        return f"time {t.isoformat()} is before {EARLIEST.year}: the receiver had no time fix"
    if t > now + FUTURE_TOLERANCE:
        return f"time {t.isoformat()} is in the future (server time {now.isoformat()})"
    if fix.mode not in MODES:
        return f"mode must be one of {MODES}, got {str(fix.mode)[:20]!r}"
    if fix.seq is not None and (
        isinstance(fix.seq, bool) or not isinstance(fix.seq, int) or not 0 <= fix.seq <= MAX_SEQ
    ):
        return f"seq must be an integer in [0, 2^63), got {str(fix.seq)[:24]!r}"
    if fix.policy_sha is not None and not (
        isinstance(fix.policy_sha, str) and _SHA.fullmatch(fix.policy_sha)
    ):
        return "policy_sha must be 8–64 lower-case hex digits"
    for value, name, low, high in (
        (fix.battery_v, "battery_v", 0.0, 100.0),
        (fix.hdop, "hdop", 0.0, 100.0),
        (fix.sats, "sats", 0, 255),
    ):
        if value is not None:
            problem = _finite(value, name, low, high)
            if problem:
                return problem
    if fix.sats is not None and not isinstance(fix.sats, int):
        return f"sats must be an integer, got {fix.sats!r}"
    return replace(
        fix,
        t=t,
        lat=float(fix.lat),
        lon=float(fix.lon),
        battery_v=None if fix.battery_v is None else float(fix.battery_v),
        hdop=None if fix.hdop is None else float(fix.hdop),
    )
