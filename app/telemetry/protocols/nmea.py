"""NMEA 0183 logs as a GPS module writes them: RMC + GGA fixes, controller mode from ``$PDNAV``.

An RMC and a GGA with the same time of day (any talker: GP, GN, GL, GA, …) make one fix: the
RMC gives date, position and validity, the GGA satellites and HDOP. ``$PDNAV,<mode>,<seq>,
<policy_sha>*hh`` (driftnav's proprietary sentence) sets the controller mode, sequence number
and policy hash of the fixes that follow it, until the next one. Other sentences (GSV, VTG, GSA,
GLL, TXT, …) are skipped whatever their state; those used must carry a correct checksum.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from datetime import UTC, date, datetime, time

from app.core.fixes import MODES, Fix, Rejected
from app.telemetry.protocols.common import (
    Item,
    MalformedTelemetry,
    check_now,
    count_check,
    finish,
    printable_problem,
    text_lines,
)

__all__ = ["PROPRIETARY", "decode_nmea", "nmea_checksum"]

PROPRIETARY = "PDNAV"
"""Address of the sentence carrying the controller's state."""

_TIME = re.compile(r"([0-9]{2})([0-9]{2})([0-9]{2})(?:\.([0-9]{1,6}))?", re.ASCII)
_DATE = re.compile(r"([0-9]{2})([0-9]{2})([0-9]{2})", re.ASCII)
_CHECKSUM = re.compile(r"[0-9A-Fa-f]{2}", re.ASCII)
# name -> (degrees and minutes, positive and negative hemisphere letters, shape for messages)
_COORDINATES = {
    "latitude": (re.compile(r"([0-9]{2})([0-9]{2}(?:\.[0-9]{1,8})?)", re.ASCII), "NS", "ddmm.mmmm"),
    "longitude": (
        re.compile(r"([0-9]{3})([0-9]{2}(?:\.[0-9]{1,8})?)", re.ASCII),
        "EW",
        "dddmm.mmmm",
    ),
}
_DECIMAL = re.compile(r"[0-9]{1,3}(?:\.[0-9]{1,4})?", re.ASCII)
_COUNT = re.compile(r"[0-9]{1,3}", re.ASCII)
_SEQ = re.compile(r"[0-9]{1,19}", re.ASCII)
_TALKER = re.compile(r"[A-Z]{2}", re.ASCII)
# RMC mode indicator (NMEA 2.3+): autonomous, differential, precise, RTK fixed/float are fixes;
# E (dead reckoning), M (manual), S (simulator) and N (no fix) are not measurements.
_RMC_FIX_MODES = frozenset("ADPRF")
_GGA_FIX_QUALITIES = frozenset("12345")  # 0 none, 6 dead reckoning, 7 manual, 8 simulator


def nmea_checksum(text: str) -> int:
    """XOR of the characters between ``$`` and ``*`` (pass them without either)."""
    value = 0
    for byte in text.encode("ascii"):
        value ^= byte
    return value


@dataclass(frozen=True)
class _Controller:
    """The $PDNAV in force: mode, seq and policy hash, or why no mode is known."""

    mode: str | None
    seq: int | None = None
    policy_sha: str | None = None
    unknown: str = ""


@dataclass
class _Epoch:
    """The RMC and GGA sentences of one time of day, and the controller state at the first."""

    line: int
    tod: time | None
    controller: _Controller
    sentences: dict[str, tuple[int, list[str]]] = field(default_factory=dict)


def decode_nmea(body: bytes, *, now: datetime, mode: str | None = None) -> list[Item]:
    """Decode an NMEA 0183 log.

    Parameters
    ----------
    body : bytes
        ASCII sentences, one per line (LF or CRLF); blank lines and ``# …`` comments skipped.
    now : datetime
        The server's clock (timezone-aware), for the future-time check.
    mode : {"drift", "actuate"}, optional
        Controller mode of fixes before the first ``$PDNAV`` (a request parameter).

    Returns
    -------
    list of Fix or Rejected
        One entry per fix (an RMC/GGA pair of one time, or either alone), per used sentence that
        fails its checksum or syntax, and per line that is not a sentence, in line order;
        ``Rejected.index`` is the entry's position and its reason names the line, from 1.

    Raises
    ------
    MalformedTelemetry
        ``mode`` is not a controller mode, a line is longer than 512 bytes, or the log holds
        more than 10 000 entries.
    """
    check_now(now)
    if mode is not None and mode not in MODES:
        raise MalformedTelemetry(f"mode must be one of {MODES}, got {str(mode)[:20]!r}")
    controller = _Controller(mode) if mode else _Controller(None, unknown=_NO_MODE)
    entries: list[tuple[int, Fix | str]] = []  # (line, fix or reason), sorted by line at the end
    epoch: _Epoch | None = None

    def add(line: int, value: Fix | str) -> None:
        entries.append((line, value))
        count_check(len(entries), "NMEA fixes")

    for number, line in text_lines(body, "NMEA"):
        if not line.startswith(("$", "!")) and printable_problem(line.rpartition("$")[0]):
            # A receiver's binary output (u-blox UBX) glued in front of a sentence: the
            # sentence is what follows the last '$', and its checksum says if it is whole.
            line = line[line.rindex("$") :]
        if not line.startswith("$"):
            if not line.startswith("!"):  # ! encapsulates other data (AIS): not ours, skipped
                add(number, f"line {number}: not an NMEA sentence ({line[:12]!r})")
            continue
        kind = _kind(re.split(r"[,*]", line[1:], maxsplit=1)[0])
        if kind is None:
            continue
        fields = _fields(line)
        if kind == PROPRIETARY:
            controller = _controller(number, fields)
            continue
        if isinstance(fields, str):
            add(number, f"line {number}: {fields}")
            continue
        tod = _time_of_day(fields[1]) if len(fields) > 1 else None
        if isinstance(tod, str):
            add(number, f"line {number}: {kind} {tod}")
            continue
        if epoch is None or epoch.tod != tod or kind in epoch.sentences:
            if epoch is not None:
                add(epoch.line, _epoch_fix(epoch))
            epoch = _Epoch(number, tod, controller)
        epoch.sentences[kind] = (number, fields)
    if epoch is not None:
        add(epoch.line, _epoch_fix(epoch))
    entries.sort(key=lambda entry: entry[0])
    return [
        finish(value, index, f"line {line}", now)
        if isinstance(value, Fix)
        else Rejected(index, value)
        for index, (line, value) in enumerate(entries)
    ]


_NO_MODE = (
    f"no controller mode: send ${PROPRIETARY},<drift|actuate>,<seq>,<policy_sha>*hh before the "
    "fixes, or the mode request parameter"
)


def _kind(address: str) -> str | None:
    """``"RMC"``, ``"GGA"`` or ``"PDNAV"`` for the sentences used, None for the others."""
    if address == PROPRIETARY:
        return PROPRIETARY
    if len(address) == 5 and _TALKER.fullmatch(address[:2]) and address[2:] in ("RMC", "GGA"):
        return address[2:]
    return None


def _fields(line: str) -> list[str] | str:
    """The sentence's fields (address first) once characters and checksum pass; else why not."""
    problem = printable_problem(line)
    if problem:
        return problem
    star = line.rfind("*")
    if star < 0:
        return "no checksum: a sentence ends in *hh (truncated?)"
    given = line[star + 1 :]
    if not _CHECKSUM.fullmatch(given):
        return f"checksum {given[:8]!r} is not 2 hex digits (truncated?)"
    computed = nmea_checksum(line[1:star])
    if int(given, 16) != computed:
        return f"checksum {given.upper()} does not match {computed:02X} computed from the sentence"
    return line[1:star].split(",")


def _controller(number: int, fields: list[str] | str) -> _Controller:
    """The state a ``$PDNAV`` sets: mode, seq and policy hash, or why the mode is now unknown."""
    where = f"the ${PROPRIETARY} on line {number}"
    if isinstance(fields, str):
        return _Controller(None, unknown=f"{where} is unusable: {fields}")
    mode, seq, sha = [*fields[1:], "", "", ""][:3]  # later fields are for later versions
    if mode not in MODES:
        return _Controller(None, unknown=f"{where} gives mode {mode[:20]!r}, not drift or actuate")
    if seq and not _SEQ.fullmatch(seq):
        return _Controller(None, unknown=f"{where} gives seq {seq[:24]!r}, not decimal digits")
    return _Controller(mode, int(seq) if seq else None, sha or None)


def _time_of_day(text: str) -> time | str | None:
    """The time ``hhmmss[.s…]`` (None when empty, as before a receiver has time), or why not."""
    if not text:
        return None
    match = _TIME.fullmatch(text)
    try:
        if match is None:
            raise ValueError
        hour, minute, second = int(match[1]), int(match[2]), int(match[3])
        return time(hour, minute, second, int((match[4] or "").ljust(6, "0")), tzinfo=UTC)
    except ValueError:
        return f"time {text[:16]!r} is not hhmmss.ss"


def _epoch_fix(epoch: _Epoch) -> Fix | str:
    """The fix of one time of day, or why there is none (checks in the order a person asks)."""
    rmc = epoch.sentences.get("RMC")
    gga = epoch.sentences.get("GGA")
    if rmc is not None:
        number, fields = rmc
        if len(fields) < 10:
            return f"line {number}: RMC has {len(fields) - 1} fields, needs at least 9"
        if fields[2] != "A":
            return f"line {number}: no fix (RMC status {fields[2][:4] or 'empty'})"
        if len(fields) > 12 and fields[12] and fields[12] not in _RMC_FIX_MODES:
            return f"line {number}: no GPS fix (RMC mode indicator {fields[12][:4]!r})"
    if gga is not None:
        number, fields = gga
        if len(fields) < 9:
            return f"line {number}: GGA has {len(fields) - 1} fields, needs at least 8"
        if fields[6] not in _GGA_FIX_QUALITIES:
            return f"line {number}: no fix (GGA quality {fields[6][:4] or 'empty'})"
    if rmc is None:
        at = epoch.tod.strftime("%H:%M:%S") if epoch.tod else "no time"
        return f"line {epoch.line}: GGA ({at}) has no RMC of the same time, and GGA has no date"
    if epoch.controller.mode is None:
        return f"line {epoch.line}: {epoch.controller.unknown}"
    number, fields = rmc
    t = _fix_time(fields[9], epoch.tod)
    lat = _coordinate(fields[3], fields[4], "latitude")
    lon = _coordinate(fields[5], fields[6], "longitude")
    for value in (t, lat, lon):
        if isinstance(value, str):
            return f"line {number}: {value}"
    hdop = sats = None
    if gga is not None:
        number, fields = gga
        hdop = _optional(fields[8], _DECIMAL, float, "HDOP")
        sats = _optional(fields[7], _COUNT, int, "satellite count")
        for value in (hdop, sats):
            if isinstance(value, str):
                return f"line {number}: {value}"
    return Fix(
        t=t,
        lat=lat,
        lon=lon,
        mode=epoch.controller.mode,
        seq=epoch.controller.seq,
        policy_sha=epoch.controller.policy_sha,
        hdop=hdop,
        sats=sats,
    )


def _fix_time(text: str, tod: time | None) -> datetime | str:
    """UTC time from an RMC date ``ddmmyy`` and the time of day; years 80–99 are 1980–1999."""
    match = _DATE.fullmatch(text)
    if match is None or tod is None:
        return f"RMC date {text[:8]!r} or time is missing or not ddmmyy"
    day, month, year = int(match[1]), int(match[2]), int(match[3])
    try:
        return datetime.combine(date(year + (1900 if year >= 80 else 2000), month, day), tod)
    except ValueError:
        return f"RMC date {text!r} is not a valid date"


def _coordinate(text: str, hemisphere: str, name: str) -> float | str:
    """Signed degrees from ``(d)ddmm.mmmm`` and its hemisphere letter, or why not."""
    pattern, letters, shape = _COORDINATES[name]
    if not text:
        return f"no position (empty {name})"
    match = pattern.fullmatch(text)
    if match is None:
        return f"{name} {text[:16]!r} is not {shape}"
    minutes = float(match[2])
    if minutes >= 60:
        return f"{name} {text!r} has {minutes:g} minutes"
    if len(hemisphere) != 1 or hemisphere not in letters:
        return f"{name} hemisphere {hemisphere[:4]!r} is not {letters[0]} or {letters[1]}"
    degrees = int(match[1]) + minutes / 60
    return -degrees if hemisphere == letters[1] else degrees


def _optional(
    text: str, pattern: re.Pattern[str], kind: type, name: str
) -> float | int | str | None:
    """A GGA number, None when empty, or why it is not one."""
    if not text:
        return None
    if not pattern.fullmatch(text):
        return f"GGA {name} {text[:12]!r} is not a number"
    return kind(text)
