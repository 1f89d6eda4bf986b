"""DN1, the compact line protocol for GSM modems: one fix per ASCII line, CRC-16 protected.

``DN1,<t>,<lat>,<lon>,<mode>[,<tag><value>]…*<crc>`` — unix seconds (up to 3 decimals),
microdegrees, ``D``/``A``, optional tagged fields, and CRC-16/CCITT-FALSE of everything before the
``*`` in 4 hex digits. ``docs/telemetry-protocol.md`` is the specification; this module and the
emulator (through :func:`encode_line`) share the one implementation.
"""

from __future__ import annotations

import binascii
import re
from collections.abc import Callable
from datetime import UTC, datetime, timedelta

from app.core.fixes import Fix, Rejected, check_fix
from app.telemetry.protocols.common import (
    Item,
    check_now,
    count_check,
    finish,
    printable_problem,
    text_lines,
)

__all__ = ["PREFIX", "crc16", "decode_lines", "encode_line"]

PREFIX = "DN1"
"""Protocol name and version: ``DN`` (driftnav) and the version number."""

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_MICRO = 1_000_000  # coordinates are integer microdegrees
_MODE_LETTER = {"drift": "D", "actuate": "A"}
_LETTER_MODE = {letter: mode for mode, letter in _MODE_LETTER.items()}
_TIME = re.compile(r"([0-9]{1,11})(?:\.([0-9]{1,3}))?", re.ASCII)
_DEGREES = re.compile(r"-?[0-9]{1,10}", re.ASCII)
_CRC = re.compile(r"[0-9A-Fa-f]{4}", re.ASCII)
_VERSION = re.compile(r"DN[0-9]+", re.ASCII)


def _digits(width: int, scale: int) -> Callable[[str], int | float | None]:
    pattern = re.compile(f"[0-9]{{1,{width}}}", re.ASCII)

    def parse(value: str) -> int | float | None:
        if not pattern.fullmatch(value):
            return None
        return int(value) if scale == 1 else int(value) / scale

    return parse


# tag letter -> (Fix field, parser returning None for bad text, what the value must be), in the
# order encode_line writes them; check_fix judges the policy prefix's hex digits.
_TAGS: dict[str, tuple[str, Callable[[str], object], str]] = {
    "s": ("seq", _digits(19, 1), "the sequence number, decimal digits"),
    "p": ("policy_sha", str, "the policy's SHA-256 prefix"),
    "b": ("battery_v", _digits(6, 1000), "battery millivolts, decimal digits"),
    "h": ("hdop", _digits(5, 100), "HDOP × 100, decimal digits"),
    "n": ("sats", _digits(3, 1), "satellites used, decimal digits"),
}


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection); ``b"123456789"`` → 0x29B1."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_line(fix: Fix) -> str:
    """The DN1 line for ``fix``, without a line ending.

    Time is rounded to the millisecond, coordinates to 1e-6°, battery to 1 mV, HDOP to 0.01.

    Raises
    ------
    ValueError
        ``fix`` is not storable (:func:`~app.core.fixes.check_fix`, judged at its own time).
    """
    checked = check_fix(fix, fix.t if isinstance(fix.t, datetime) else _EPOCH)
    if isinstance(checked, str):
        raise ValueError(f"cannot encode the fix: {checked}")
    micros = (checked.t - _EPOCH) // timedelta(microseconds=1)
    millis = (micros + 500) // 1000
    seconds, fraction = divmod(millis, 1000)
    t = f"{seconds}.{fraction:03d}".rstrip("0") if fraction else str(seconds)
    fields = [
        PREFIX,
        t,
        str(round(checked.lat * _MICRO)),
        str(round(checked.lon * _MICRO)),
        _MODE_LETTER[checked.mode],
    ]
    values = {
        "seq": checked.seq,
        "policy_sha": checked.policy_sha,
        "battery_v": None if checked.battery_v is None else round(checked.battery_v * 1000),
        "hdop": None if checked.hdop is None else round(checked.hdop * 100),
        "sats": checked.sats,
    }
    fields += [
        f"{letter}{values[name]}"
        for letter, (name, _, _) in _TAGS.items()
        if values[name] is not None
    ]
    payload = ",".join(fields)
    return f"{payload}*{crc16(payload.encode('ascii')):04X}"


def decode_lines(body: bytes, *, now: datetime) -> list[Item]:
    """Decode a text/plain body of DN1 lines.

    Parameters
    ----------
    body : bytes
        ASCII lines ending in LF or CRLF; blank lines and comments (``# …``) are skipped.
    now : datetime
        The server's clock (timezone-aware), for the future-time check.

    Returns
    -------
    list of Fix or Rejected
        One entry per line that is neither blank nor a comment, in order; ``Rejected.index`` is
        the entry's position in this list and its reason names the physical line,
        ``line <n>:``, counted from 1.

    Raises
    ------
    MalformedTelemetry
        A line is longer than 512 bytes, or more than 10 000 lines carry fixes.
    """
    check_now(now)
    items: list[Item] = []
    for number, line in text_lines(body, "DN1"):
        count_check(len(items) + 1, "DN1 lines")
        items.append(_line(len(items), number, line, now))
    return items


def _line(index: int, number: int, line: str, now: datetime) -> Item:
    where = f"line {number}"
    fields_or_problem = _checked_fields(line)
    if isinstance(fields_or_problem, str):
        return Rejected(index, f"{where}: {fields_or_problem}")
    fields = fields_or_problem
    if len(fields) < 5:
        return Rejected(index, f"{where}: needs t, lat, lon and mode after {PREFIX}")
    _, t_text, lat_text, lon_text, mode_text, *tags = fields
    time = _TIME.fullmatch(t_text)
    if time is None:
        return Rejected(index, f"{where}: time {t_text!r} is not unix seconds (≤ 3 decimals)")
    millis = int(time[1]) * 1000 + int((time[2] or "").ljust(3, "0"))
    position = []
    for text, name in ((lat_text, "lat"), (lon_text, "lon")):
        if not _DEGREES.fullmatch(text):
            return Rejected(index, f"{where}: {name} {text!r} is not integer microdegrees")
        position.append(int(text) / _MICRO)
    mode = _LETTER_MODE.get(mode_text)
    if mode is None:
        return Rejected(index, f"{where}: mode {mode_text!r} is not D (drift) or A (actuate)")
    optional = _tags(tags)
    if isinstance(optional, str):
        return Rejected(index, f"{where}: {optional}")
    fix = Fix(
        t=_EPOCH + timedelta(milliseconds=millis),
        lat=position[0],
        lon=position[1],
        mode=mode,
        **optional,
    )
    return finish(fix, index, where, now)


def _checked_fields(line: str) -> list[str] | str:
    """The line's comma-separated fields once prefix, characters and CRC pass; else why not."""
    if line.startswith("#"):
        return "neither a comment ('# ', hash and space) nor a DN1 line"
    if not line.startswith("DN"):
        return f"not a {PREFIX} line (starts with {line[:12]!r})"
    problem = printable_problem(line)
    if problem:
        return problem
    star = line.rfind("*")
    if star < 0:
        return f"no checksum: a {PREFIX} line ends in *XXXX (truncated?)"
    given = line[star + 1 :]
    if not _CRC.fullmatch(given):
        return f"checksum {given[:8]!r} is not 4 hex digits (truncated?)"
    payload = line[:star]
    computed = crc16(payload.encode("ascii"))
    if int(given, 16) != computed:
        return f"checksum {given.upper()} does not match {computed:04X} computed from the line"
    fields = payload.split(",")
    if fields[0] != PREFIX:
        if _VERSION.fullmatch(fields[0]):
            return f"protocol version {fields[0]} is not supported (this server reads {PREFIX})"
        return f"not a {PREFIX} line (starts with {line[:12]!r})"
    return fields


def _tags(tags: list[str]) -> dict[str, object] | str:
    """Fix fields from the tagged fields, or why they are unusable; unknown letters are skipped."""
    values: dict[str, object] = {}
    seen = set()
    for tag in tags:
        letter, text = tag[:1], tag[1:]
        if not tag:
            return "empty tag (two commas in a row)"
        if not "a" <= letter <= "z":
            return f"tag {tag[:12]!r} does not start with a lower-case letter"
        if letter in seen:
            return f"tag {letter} appears twice"
        seen.add(letter)
        if letter not in _TAGS:
            continue
        name, parse, meaning = _TAGS[letter]
        value = parse(text)
        if value is None:
            return f"tag {letter} {text[:24]!r} must be {meaning}"
        values[name] = value
    return values
