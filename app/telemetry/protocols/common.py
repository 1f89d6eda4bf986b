"""What every telemetry decoder shares: the request-level error, the limits, and the last step.

A decoder returns one entry per input item, in input order: a checked :class:`~app.core.fixes.Fix`
or a :class:`~app.core.fixes.Rejected` whose ``index`` is the entry's position in that list.
Problems with the request as a whole raise :class:`MalformedTelemetry`; a bad item never does.
"""

from __future__ import annotations

import codecs
import json
import re
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

from app.core.fixes import Fix, Rejected, check_fix

__all__ = [
    "MAX_FIXES_PER_REQUEST",
    "MAX_LINE_BYTES",
    "Item",
    "MalformedTelemetry",
    "check_now",
    "count_check",
    "finish",
    "iso_time",
    "load_json",
    "printable_problem",
    "text_lines",
    "unix_time",
]

MAX_FIXES_PER_REQUEST = 10_000
"""Most items one request may carry; a drifter buffering longer sends several requests."""

MAX_LINE_BYTES = 512
"""Longest line (without its line ending) the text protocols accept."""

Item = Fix | Rejected

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_UNIX_RANGE = 1e11  # seconds; far beyond any storable fix, still inside datetime's range
_ISO = re.compile(
    r"[0-9]{4}-[0-9]{2}-[0-9]{2}[T ][0-9]{2}:[0-9]{2}(?::[0-9]{2}(?:\.[0-9]{1,9})?)?"
    r"(?P<zone>Z|[+-][0-9]{2}:?[0-9]{2})?",
    re.ASCII,
)
_BIG_INT_DIGITS = 25  # longer JSON integers become floats (inf), rejected per item


class MalformedTelemetry(ValueError):
    """The request as a whole cannot be decoded; the message says what to change."""


def check_now(now: datetime) -> None:
    """Refuse a naive server clock: fix times are compared in UTC."""
    if not isinstance(now, datetime) or now.utcoffset() is None:
        raise ValueError(f"now must be a timezone-aware datetime, got {now!r}")


def finish(fix: Fix, index: int, where: str, now: datetime) -> Item:
    """``fix`` through :func:`~app.core.fixes.check_fix`, or its rejection prefixed by ``where``."""
    checked = check_fix(fix, now)
    return checked if isinstance(checked, Fix) else Rejected(index, f"{where}: {checked}")


def count_check(count: int, what: str) -> None:
    """Raise once a request carries more than :data:`MAX_FIXES_PER_REQUEST` items."""
    if count > MAX_FIXES_PER_REQUEST:
        raise MalformedTelemetry(
            f"more than {MAX_FIXES_PER_REQUEST} {what} in one request; send them in several"
        )


def text_lines(body: bytes, protocol: str) -> Iterator[tuple[int, str]]:
    """``(line number from 1, text)`` of each line that is neither blank nor a comment.

    Lines end in LF or CRLF and are stripped of spaces, tabs and CR at both ends. A comment is
    ``#`` alone or followed by a space or tab, so a corrupted first byte is not mistaken for one.
    Bytes are mapped 1:1 to characters (Latin-1): a non-ASCII byte rejects its line, not the
    request, because a GSM link may corrupt one byte of a long batch.
    """
    if not isinstance(body, bytes | bytearray | memoryview):
        raise MalformedTelemetry(f"{protocol} body must be bytes, got {type(body).__name__}")
    data = bytes(body)
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    for number, raw in enumerate(data.split(b"\n"), 1):
        line = raw.strip(b" \t\r")
        if len(line) > MAX_LINE_BYTES:
            raise MalformedTelemetry(
                f"line {number} of the {protocol} body is {len(line)} bytes; lines end in LF or "
                f"CRLF and hold at most {MAX_LINE_BYTES} bytes (is the body compressed, or not "
                f"{protocol} text?)"
            )
        if not line or line == b"#" or line.startswith((b"# ", b"#\t")):
            continue
        yield number, line.decode("latin-1")


def printable_problem(text: str) -> str | None:
    """Why ``text`` is not printable ASCII (naming the first bad byte and its column), or None."""
    if text.isascii() and text.isprintable():
        return None
    column, char = next((i, c) for i, c in enumerate(text) if not (c.isascii() and c.isprintable()))
    return f"byte 0x{ord(char):02X} at column {column + 1} is not printable ASCII"


def load_json(body: bytes, what: str) -> object:
    """The JSON value of ``body`` (UTF-8, optional BOM); NaN and 1e400 are left for the fix check."""
    if not isinstance(body, bytes | bytearray | memoryview):
        raise MalformedTelemetry(f"{what} body must be bytes, got {type(body).__name__}")
    try:
        text = bytes(body).decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise MalformedTelemetry(
            f"{what} body is not UTF-8: byte 0x{bytes(body)[error.start]:02X} at offset "
            f"{error.start}"
        ) from None
    try:
        return json.loads(text, parse_int=_json_int)
    except RecursionError:
        raise MalformedTelemetry(f"{what} body is nested too deeply to be telemetry") from None
    except ValueError as error:
        raise MalformedTelemetry(f"{what} body is not JSON: {error}") from None


def _json_int(text: str) -> int | float:
    return int(text) if len(text) <= _BIG_INT_DIGITS else float(text)


def unix_time(seconds: object) -> datetime | str:
    """UTC time of unix ``seconds`` (int or float), or why it is not one."""
    if isinstance(seconds, bool) or not isinstance(seconds, int | float):
        return f"time must be ISO 8601 text or unix seconds, got {type(seconds).__name__}"
    if not -_UNIX_RANGE < seconds < _UNIX_RANGE:  # also catches NaN
        return f"time {seconds!r} is not unix seconds"
    return _EPOCH + timedelta(seconds=seconds)


def iso_time(text: str, *, naive_is_utc: bool) -> datetime | str:
    """UTC time of ISO 8601 ``text`` (``T`` or space, ``Z`` or ``±hh:mm``), or why it is not one.

    Without ``naive_is_utc`` a time without an offset is refused: its zone is unknown.
    """
    shown = repr(text[:40])
    match = _ISO.fullmatch(text)
    if match is None:
        return f"time {shown} is not ISO 8601 (e.g. 2026-06-01T12:00:00Z)"
    if match["zone"] is None and not naive_is_utc:
        return f"time {shown} has no UTC offset; end it in Z or +hh:mm"
    try:
        t = datetime.fromisoformat(text)
    except ValueError as error:
        return f"time {shown} is not a valid time: {error}"
    return (t if t.utcoffset() is not None else t.replace(tzinfo=UTC)).astimezone(UTC)
