"""The OsmAnd / Traccar Client HTTP protocol, so phones and off-the-shelf trackers stand in for drifters.

Two forms, as Traccar's ``osmand`` decoder reads them:

- query parameters (or a form-encoded body): ``id``/``deviceid``, ``lat`` and ``lon`` (or
  ``location=lat,lon``), ``timestamp`` (unix seconds, unix milliseconds from 2^31 on, or ISO
  8601; without an offset it is UTC), ``hdop``, ``valid``, ``mock`` (``true``: refused, as in JSON), and ``batt``, ``accuracy``, ``speed``,
  ``bearing``, ``altitude`` … which a :class:`~app.core.fixes.Fix` does not carry;
- the Traccar Client JSON body: ``{"device_id", "location": {"timestamp", "coords":
  {"latitude", "longitude", …}, "battery": {"level", …}, "mock", …}}``, ``location`` also a list.

A phone has no controller: the mode comes from a ``mode`` query parameter, by default ``drift``.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Mapping
from datetime import datetime
from urllib.parse import parse_qsl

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

__all__ = ["MAX_DEVICE_ID", "decode_osmand"]

MAX_DEVICE_ID = 64
"""Longest device id, as long as a drifter's name."""

_MILLIS_FROM = 2**31 - 1  # Traccar's rule: a smaller integer timestamp is seconds, else ms
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
_UNIX = re.compile(r"[0-9]{1,15}(?:\.[0-9]{1,6})?", re.ASCII)
_MAX_FORM_FIELDS = 100


def decode_osmand(
    query: Mapping[str, str], body: bytes | None, *, now: datetime
) -> tuple[str, list[Item]]:
    """Decode one OsmAnd / Traccar Client request.

    Parameters
    ----------
    query : mapping of str to str
        The URL's query parameters.
    body : bytes or None
        The request body: empty, form-encoded parameters, or Traccar Client JSON (it starts
        with ``{``).
    now : datetime
        The server's clock (timezone-aware), for the future-time check.

    Returns
    -------
    device_id : str
        The device the request names (``id``/``deviceid``, or ``device_id`` in JSON); the
        caller checks that the authenticated drifter may post for it.
    items : list of Fix or Rejected
        One entry per location (one for the query form), in order; reasons start ``fix <index>:``.

    Raises
    ------
    MalformedTelemetry
        No device id, disagreeing ids, an id that is empty, too long or has control
        characters, a body that is neither form data nor JSON, or over 10 000 locations.
    """
    check_now(now)
    params = dict(query)
    data = bytes(body or b"")
    if data.lstrip().startswith(b"{"):
        return _json_form(params, load_json(data, "Traccar Client JSON"), now)
    if data.strip():
        try:
            form = parse_qsl(
                data.decode("utf-8"), keep_blank_values=True, max_num_fields=_MAX_FORM_FIELDS
            )
        except (UnicodeDecodeError, ValueError) as error:
            raise MalformedTelemetry(f"OsmAnd form body is unreadable: {error}") from None
        params = {**dict(form), **params}
    device = _device_id([params.get("id"), params.get("deviceid")])
    return device, [_query_fix(params, params.get("mode", "drift"), now)]


def _device_id(candidates: list[object]) -> str:
    """The one device id the request gives, checked like a drifter name."""
    given = [value for value in candidates if value is not None]
    if not given:
        raise MalformedTelemetry("the request names no device: add id=<device id> to the query")
    for value in given:
        if not isinstance(value, str):
            raise MalformedTelemetry(f"device id must be text, got {type(value).__name__}")
    if len(set(given)) > 1:
        raise MalformedTelemetry("the request names several different device ids")
    device = given[0]
    if not 1 <= len(device) <= MAX_DEVICE_ID or any(
        unicodedata.category(c) == "Cc" for c in device
    ):
        raise MalformedTelemetry(
            f"device id {device[:MAX_DEVICE_ID]!r} must be 1–{MAX_DEVICE_ID} characters "
            "without control characters"
        )
    return device


_MOCK = "the phone reports a mock (simulated) location"


def _is_mock(value: object) -> bool:
    """``mock`` as every form sends it: JSON ``true``, or ``true``/``1`` as text."""
    return value is True or (isinstance(value, str) and value.strip().lower() in ("true", "1"))


def _query_fix(params: Mapping[str, str], mode: str, now: datetime) -> Item:
    where = "fix 0"
    if _is_mock(params.get("mock")):
        return Rejected(0, f"{where}: {_MOCK}")
    valid = params.get("valid")
    if valid is not None and valid.lower() not in ("true", "1"):
        return Rejected(0, f"{where}: the device marks the fix invalid (valid={valid[:8]!r})")
    if "lat" in params or "lon" in params:
        lat_text, lon_text = params.get("lat", ""), params.get("lon", "")
    elif "location" in params:
        lat_text, _, lon_text = params["location"].partition(",")
    else:
        return Rejected(0, f"{where}: no position (lat and lon, or location=lat,lon)")
    numbers = {}
    for name, text in (("lat", lat_text), ("lon", lon_text), ("hdop", params.get("hdop"))):
        if text is None:
            continue
        if not _NUMBER.fullmatch(text):
            return Rejected(0, f"{where}: {name} {text[:24]!r} is not a number")
        numbers[name] = float(text)
    t = _time(params.get("timestamp"))
    if isinstance(t, str):
        return Rejected(0, f"{where}: {t}")
    fix = Fix(t=t, lat=numbers["lat"], lon=numbers["lon"], mode=mode, hdop=numbers.get("hdop"))
    return finish(fix, 0, where, now)


def _json_form(params: Mapping[str, str], data: object, now: datetime) -> tuple[str, list[Item]]:
    if not isinstance(data, dict):
        raise MalformedTelemetry(
            "Traccar Client JSON must be an object with device_id and location"
        )
    device = _device_id([data.get("device_id"), params.get("id"), params.get("deviceid")])
    locations = data.get("location")
    if isinstance(locations, dict):
        locations = [locations]
    if not isinstance(locations, list):
        raise MalformedTelemetry('Traccar Client JSON has no "location" object or list')
    count_check(len(locations), "locations")
    mode = params.get("mode", "drift")
    mock = _is_mock(params.get("mock"))  # in the query: every location of the body
    return device, [_json_fix(index, item, mode, now, mock) for index, item in enumerate(locations)]


def _json_fix(index: int, location: object, mode: str, now: datetime, mock: bool) -> Item:
    where = f"fix {index}"
    if not isinstance(location, dict):
        return Rejected(index, f"{where}: a location must be an object")
    if mock or _is_mock(location.get("mock")):
        return Rejected(index, f"{where}: {_MOCK}")
    coords = location.get("coords")
    if not isinstance(coords, dict):
        return Rejected(index, f"{where}: no coords (the phone has no position yet)")
    t = _time(location.get("timestamp"))
    if isinstance(t, str):
        return Rejected(index, f"{where}: {t}")
    fix = Fix(t=t, lat=coords.get("latitude"), lon=coords.get("longitude"), mode=mode)
    return finish(fix, index, where, now)


def _time(value: object) -> datetime | str:
    """Fix time from a timestamp: unix s or ms (number or digits) or ISO 8601; or why not."""
    if value is None:
        return "no timestamp: the fix time must come from the device"
    if isinstance(value, str):
        if not _UNIX.fullmatch(value):
            return iso_time(value, naive_is_utc=True)
        value = float(value) if "." in value else int(value)
    if not isinstance(value, bool) and isinstance(value, int | float) and value >= _MILLIS_FROM:
        return unix_time(value / 1000)
    return unix_time(value)
