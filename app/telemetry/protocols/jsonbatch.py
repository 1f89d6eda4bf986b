"""JSON batches: ``[{t, lat, lon, mode, seq?, policy_sha?, battery_v?, hdop?, sats?}, …]``.

The body is a list of fix objects or ``{"fixes": [...]}``. ``t`` is ISO 8601 text with an offset
(``Z`` or ``±hh:mm``) or unix seconds (a number, fractions kept to the microsecond). Fields keep
:class:`~app.core.fixes.Fix`'s names and units; ``null`` is the same as absent; unknown fields are
ignored so a drifter may send more than this server stores.
"""

from __future__ import annotations

from datetime import datetime

from app.core.fixes import Fix, Rejected
from app.telemetry.protocols.common import (
    Item,
    MalformedTelemetry,
    check_now,
    count_check,
    finish,
    iso_time,
    load_json,
    unix_time,
)

__all__ = ["decode_json_batch"]

_REQUIRED = ("t", "lat", "lon", "mode")
_OPTIONAL = ("seq", "policy_sha", "battery_v", "hdop", "sats")


def decode_json_batch(body: bytes, *, now: datetime) -> list[Item]:
    """Decode a JSON batch of fixes.

    Parameters
    ----------
    body : bytes
        The request body, UTF-8 JSON.
    now : datetime
        The server's clock (timezone-aware), for the future-time check.

    Returns
    -------
    list of Fix or Rejected
        One entry per element of the list, in order; ``Rejected.index`` is the element's
        position and its reason starts ``fix <index>:``.

    Raises
    ------
    MalformedTelemetry
        The body is not UTF-8 JSON, not a list (or ``{"fixes": list}``), or holds more than
        :data:`~app.telemetry.protocols.common.MAX_FIXES_PER_REQUEST` elements.
    """
    check_now(now)
    data = load_json(body, "JSON batch")
    if isinstance(data, dict):
        if not isinstance(data.get("fixes"), list):
            raise MalformedTelemetry(
                'a JSON batch object must hold a "fixes" list; send [fix, …] or {"fixes": [fix, …]}'
            )
        data = data["fixes"]
    if not isinstance(data, list):
        raise MalformedTelemetry(
            f'a JSON batch must be a list of fixes or {{"fixes": [...]}}, got {_kind(data)}'
        )
    count_check(len(data), "fixes")
    return [_fix(index, item, now) for index, item in enumerate(data)]


def _fix(index: int, item: object, now: datetime) -> Item:
    where = f"fix {index}"
    if not isinstance(item, dict):
        return Rejected(
            index, f"{where}: must be an object with t, lat, lon and mode, got {_kind(item)}"
        )
    missing = [name for name in _REQUIRED if item.get(name) is None]
    if missing:
        return Rejected(index, f"{where}: {', '.join(missing)} missing")
    raw_t = item["t"]
    t = iso_time(raw_t, naive_is_utc=False) if isinstance(raw_t, str) else unix_time(raw_t)
    if isinstance(t, str):
        return Rejected(index, f"{where}: t: {t}")
    fix = Fix(
        t=t,
        lat=item["lat"],
        lon=item["lon"],
        mode=item["mode"],
        **{name: item.get(name) for name in _OPTIONAL},
    )
    return finish(fix, index, where, now)


def _kind(value: object) -> str:
    """The JSON name of ``value``'s type, for messages."""
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}
    if value is None:
        return "null"
    return names.get(type(value), "a number")
