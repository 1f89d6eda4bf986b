"""Policy file format v1: byte layout, header fields and every container check.

Plain standard library, so the numpy codec (:mod:`app.core.policyfile`) and the on-board
decoder share one definition of the layout and one set of checks. ``docs/policy-format.md``
describes the same layout byte by byte for firmware authors.

A file is a 248-byte fixed header (with its own CRC32) followed by four sections in a fixed
order, each a 20-byte section header and a payload that is optionally row-delta filtered and
zlib compressed. Arrays are row-major ``[row, col] = [y, x]`` with row 0 the southern-most.
"""

from __future__ import annotations

import hashlib
import math
import struct
import sys
import zlib
from array import array
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from itertools import accumulate

from app.core.errors import InvalidInput, PolicyFormatError
from app.core.onboard.utm import utm_zone

__all__ = [
    "FLAG_DELTA",
    "FLAG_ZLIB",
    "HEADER_SIZE",
    "HEADING_SCALE",
    "HEADING_UNDEFINED",
    "MAGIC",
    "MAX_CELLS",
    "NAME_BYTES",
    "SECTION_HEADER_SIZE",
    "SECTION_TAGS",
    "TIME_INF",
    "TIME_MAX_CODE",
    "TIME_SCALE",
    "VALIDITY_PERIODS",
    "VERSION",
    "GridRef",
    "ParsedFile",
    "PolicyMeta",
    "Validity",
    "build",
    "check_speeds",
    "decode_time",
    "parse",
    "policy_id",
]

MAGIC = b"DNPF"
VERSION = 1
MAX_CELLS = 1 << 24
"""Largest ``nx·ny`` a v1 reader accepts (4096², 32 MiB per time array): checked before any
allocation so a hostile header cannot make the reader reserve gigabytes."""

TIME_SCALE = 10
"""Time codes count tenths of a second."""
TIME_INF = 0xFFFF
"""Time code for ∞ (never reaches the set)."""
TIME_MAX_CODE = 0xFFFE
"""Largest finite time code, 6553.4 s. ``V_shore`` saturates here (a lower bound stays a lower
bound); a ``V_center`` above it is stored as ∞ (an upper bound stays an upper bound)."""

HEADING_SCALE = 127
"""Heading components are stored as ``round(127·h)`` in int8."""
HEADING_UNDEFINED = -128
"""Both int8 components equal to this mark a cell without a heading."""

FLAG_ZLIB = 0x01
"""Section flag: the stored payload is a zlib stream."""
FLAG_DELTA = 0x02
"""Section flag (time sections only): codes are row differences modulo 2¹⁶."""

SECTION_TAGS = (b"VSHR", b"VCTR", b"HEAD", b"SAFE")
"""The v1 sections, in file order: V_shore, V_center (uint16 time codes), heading (int8 east,
north pairs), safe set C (one bit per cell, LSB first)."""
_TIME_TAGS = (b"VSHR", b"VCTR")

VALIDITY_PERIODS = {"time_of_day": 86400.0, "tidal_phase": 360.0}
"""Validity kinds and the length of their cycle: UTC seconds of the day, tidal phase degrees."""
_VALIDITY_CODES = tuple(VALIDITY_PERIODS)

NAME_BYTES = {"window": 32, "path_choice": 32, "mission": 64}
"""UTF-8 bytes available to each name in the header (NUL padded)."""

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_MICROSECOND = timedelta(microseconds=1)

_HEADER = struct.Struct("<4sHHIHH11dqBBH32s32s64s")
_CRC = struct.Struct("<I")
_SECTION = struct.Struct("<4sB3sII")
HEADER_SIZE = _HEADER.size + _CRC.size
SECTION_HEADER_SIZE = _SECTION.size + _CRC.size


def _finite(value: float, name: str, *, positive: bool = False, minimum: float | None = None):
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidInput(f"{name} must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise InvalidInput(f"{name} must be > 0, got {value!r}")
    if minimum is not None and value < minimum:
        raise InvalidInput(f"{name} must be ≥ {minimum}, got {value!r}")
    return float(value)


def check_speeds(a_max: float, b_max: float, a_push: float) -> tuple[float, float, float]:
    """``(ā, b̄, ā_push)`` as floats, checked: ``ā, ā_push > 0`` and ``0 ≤ b̄ < ā`` (m/s)."""
    a_max = _finite(a_max, "a_max", positive=True)
    a_push = _finite(a_push, "a_push", positive=True)
    b_max = _finite(b_max, "b_max", minimum=0.0)
    if not b_max < a_max:
        raise InvalidInput(
            f"b_max ({b_max} m/s) must be below a_max ({a_max} m/s): the drifter must "
            "outrun the disturbance to reach the centre"
        )
    return a_max, b_max, a_push


@dataclass(frozen=True)
class GridRef:
    """Georeference of the policy arrays.

    Attributes
    ----------
    epsg : int
        WGS84 / UTM code of the metric CRS.
    x0, y0 : float
        Centre of cell ``[0, 0]`` (south-west corner cell), metres.
    dx, dy : float
        Cell size along x (columns, east) and y (rows, north), metres, > 0.
    nx, ny : int
        Columns and rows, each ≥ 2 (bilinear interpolation needs a 2×2 stencil) and
        ``nx·ny ≤ MAX_CELLS``.
    """

    epsg: int
    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        utm_zone(self.epsg)
        for name in ("x0", "y0", "dx", "dy"):
            positive = name in ("dx", "dy")
            object.__setattr__(self, name, _finite(getattr(self, name), name, positive=positive))
        for name in ("nx", "ny"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= 0xFFFF:
                raise InvalidInput(f"{name} must be an integer in [2, 65535], got {n!r}")
        if self.nx * self.ny > MAX_CELLS:
            raise InvalidInput(
                f"grid of {self.nx} × {self.ny} = {self.nx * self.ny} cells exceeds the v1 "
                f"limit of {MAX_CELLS} cells"
            )

    @property
    def cells(self) -> int:
        return self.nx * self.ny


@dataclass(frozen=True)
class Validity:
    """When a policy applies: a range on a cycle (UTC time of day, or tidal phase).

    ``start ≤ value < end``; when ``end < start`` the range wraps past the end of the cycle
    (e.g. 22:00–02:00 UTC); ``start == end`` means the whole cycle.

    Attributes
    ----------
    kind : {"time_of_day", "tidal_phase"}
        ``"time_of_day"``: UTC seconds since midnight in ``[0, 86400)``;
        ``"tidal_phase"``: degrees in ``[0, 360)``.
    start, end : float
        Range bounds in the unit of ``kind``.
    """

    kind: str
    start: float
    end: float

    def __post_init__(self) -> None:
        if self.kind not in VALIDITY_PERIODS:
            raise InvalidInput(f"validity kind must be one of {_VALIDITY_CODES}, got {self.kind!r}")
        for name in ("start", "end"):
            value = _finite(getattr(self, name), f"validity {name}", minimum=0.0)
            if not value < self.period:
                raise InvalidInput(
                    f"validity {name} must be < {self.period:g} for {self.kind}, got {value!r}"
                )
            object.__setattr__(self, name, value)

    @property
    def period(self) -> float:
        """Length of the cycle: 86400 s or 360°."""
        return VALIDITY_PERIODS[self.kind]

    def distance(self, value: float) -> float:
        """How far ``value`` lies outside the range along the cycle; 0 inside it."""
        value %= self.period
        if self.start == self.end or (value - self.start) % self.period < (
            (self.end - self.start) % self.period
        ):
            return 0.0
        return min((self.start - value) % self.period, (value - self.end) % self.period)

    def since_start(self, value: float) -> float:
        """Time (or phase) elapsed since the range last opened, in ``[0, period)``."""
        return (value - self.start) % self.period


@dataclass(frozen=True)
class PolicyMeta:
    """Everything in the header besides the arrays.

    Attributes
    ----------
    grid : GridRef
    a_max : float
        Maximum propulsion speed ā, m/s.
    b_max : float
        Maximum disturbance speed b̄, m/s, ``0 ≤ b_max < a_max`` (V_center uses ā − b̄).
    a_push : float
        Worst-case push speed towards the bank used for V_shore, m/s.
    validity : Validity
        When the policy applies.
    window, path_choice, mission : str
        Names of the tidal window, the path choice and the mission (UTF-8, at most
        ``NAME_BYTES`` bytes, no NUL).
    created : datetime
        Timezone-aware creation time; kept in UTC to the microsecond.
    center_s : float
        Target region threshold: ``L = {V_center ≤ center_s} ∩ C``, seconds (paper: 8 s).
    shore_s : float
        Danger region threshold: ``D = {V_shore ≤ shore_s} \\ L``, seconds (paper: 300 s).
    """

    grid: GridRef
    a_max: float
    b_max: float
    a_push: float
    validity: Validity
    window: str
    path_choice: str
    mission: str
    created: datetime
    center_s: float = 8.0
    shore_s: float = 300.0

    def __post_init__(self) -> None:
        if not isinstance(self.grid, GridRef):
            raise InvalidInput(f"grid must be a GridRef, got {type(self.grid).__name__}")
        if not isinstance(self.validity, Validity):
            raise InvalidInput(f"validity must be a Validity, got {type(self.validity).__name__}")
        a_max, b_max, a_push = check_speeds(self.a_max, self.b_max, self.a_push)
        object.__setattr__(self, "a_max", a_max)
        object.__setattr__(self, "b_max", b_max)
        object.__setattr__(self, "a_push", a_push)
        for name in ("center_s", "shore_s"):
            object.__setattr__(self, name, _finite(getattr(self, name), name, minimum=0.0))
        for name, limit in NAME_BYTES.items():
            value = getattr(self, name)
            if not isinstance(value, str) or "\0" in value:
                raise InvalidInput(f"{name} must be a string without NUL, got {value!r}")
            size = len(value.encode("utf-8"))
            if size > limit:
                raise InvalidInput(
                    f"{name} {value!r} is {size} bytes in UTF-8; format v1 stores at most {limit}"
                )
        if not isinstance(self.created, datetime) or self.created.utcoffset() is None:
            raise InvalidInput(f"created must be a timezone-aware datetime, got {self.created!r}")
        object.__setattr__(self, "created", self.created.astimezone(UTC))


@dataclass(frozen=True)
class ParsedFile:
    """A checked v1 file with its payloads undone to plain codes.

    Attributes
    ----------
    meta : PolicyMeta
    v_shore, v_center : array('H'), length ny·nx
        Time codes in host byte order, row-major (see :func:`decode_time`).
    heading : bytes, length 2·ny·nx
        int8 ``(east, north)`` pairs, ``round(127·h)``, both ``HEADING_UNDEFINED`` for none.
    safe : bytes, length ⌈ny·nx / 8⌉
        Safe set C: bit ``k % 8`` of byte ``k // 8`` for row-major cell ``k``.
    """

    meta: PolicyMeta
    v_shore: array
    v_center: array
    heading: bytes
    safe: bytes


def policy_id(data: bytes) -> str:
    """The policy's identity: SHA-256 of the whole file, hex (not stored inside the file)."""
    return hashlib.sha256(data).hexdigest()


def decode_time(code: int) -> float:
    """Seconds represented by a time code: ``code / 10``, or ``inf`` for ``TIME_INF``."""
    return math.inf if code == TIME_INF else code / TIME_SCALE


def _raw_length(tag: bytes, cells: int) -> int:
    """Uncompressed payload size: 2 bytes per cell, or one bit per cell for SAFE."""
    return (cells + 7) // 8 if tag == b"SAFE" else 2 * cells


def _codes_from_le(raw: bytes) -> array:
    codes = array("H", raw)
    if sys.byteorder == "big":
        codes.byteswap()
    return codes


def _codes_to_le(codes: array) -> bytes:
    if sys.byteorder == "big":
        codes = array("H", codes)
        codes.byteswap()
    return codes.tobytes()


def _delta_encode(codes: array, nx: int) -> array:
    previous = array("H", [0]) + codes[:-1]
    previous[::nx] = array("H", [0]) * (len(codes) // nx)
    return array("H", [(c - p) & 0xFFFF for c, p in zip(codes, previous, strict=True)])


def _delta_decode(deltas: array, nx: int) -> array:
    codes = array("H")
    for start in range(0, len(deltas), nx):
        codes.extend(c & 0xFFFF for c in accumulate(deltas[start : start + nx]))
    return codes


def _pack_name(value: str, limit: int) -> bytes:
    return value.encode("utf-8").ljust(limit, b"\0")


def _unpack_name(raw: bytes, name: str) -> str:
    text, _, padding = raw.partition(b"\0")
    if padding.strip(b"\0"):
        raise PolicyFormatError(f"header: {name} has bytes after its NUL terminator")
    try:
        return text.decode("utf-8")
    except UnicodeDecodeError as e:
        raise PolicyFormatError(f"header: {name} is not valid UTF-8 ({e.reason})") from e


def build(
    meta: PolicyMeta,
    v_shore: array,
    v_center: array,
    heading: bytes,
    safe: bytes,
    *,
    compress: bool = True,
) -> bytes:
    """Lay out a v1 file from codes (the inverse of :func:`parse`).

    Parameters
    ----------
    meta : PolicyMeta
    v_shore, v_center : array('H'), length ny·nx
        Time codes, row-major.
    heading : bytes, length 2·ny·nx
        int8 ``(east, north)`` pairs.
    safe : bytes, length ⌈ny·nx / 8⌉
        Safe-set bit plane, padding bits zero.
    compress : bool
        Row-delta filter the time sections and zlib-compress every section (level 9); without
        it the payloads are stored as they are, for readers that map the file directly.
    """
    grid = meta.grid
    validity = meta.validity
    created_us = (meta.created - _EPOCH) // _MICROSECOND
    header = _HEADER.pack(
        MAGIC,
        VERSION,
        HEADER_SIZE,
        grid.epsg,
        grid.nx,
        grid.ny,
        grid.x0,
        grid.y0,
        grid.dx,
        grid.dy,
        meta.center_s,
        meta.shore_s,
        meta.a_max,
        meta.b_max,
        meta.a_push,
        validity.start,
        validity.end,
        created_us,
        _VALIDITY_CODES.index(validity.kind),
        0,
        len(SECTION_TAGS),
        *(_pack_name(getattr(meta, name), limit) for name, limit in NAME_BYTES.items()),
    )
    out = [header, _CRC.pack(zlib.crc32(header))]
    for tag, payload in zip(SECTION_TAGS, (v_shore, v_center, heading, safe), strict=True):
        expected = _raw_length(tag, grid.cells)
        raw = _codes_to_le(payload) if tag in _TIME_TAGS else bytes(payload)
        if len(raw) != expected:
            raise InvalidInput(
                f"section {tag.decode()} has {len(raw)} bytes, the {grid.ny} × {grid.nx} grid "
                f"needs {expected}"
            )
        flags, stored = 0, raw
        if compress:
            if tag in _TIME_TAGS:
                flags |= FLAG_DELTA
                stored = _codes_to_le(_delta_encode(payload, grid.nx))
            flags |= FLAG_ZLIB
            stored = zlib.compress(stored, 9)
        head = _SECTION.pack(tag, flags, bytes(3), len(raw), len(stored))
        out += [head, _CRC.pack(zlib.crc32(stored, zlib.crc32(head))), stored]
    return b"".join(out)


def parse(data: bytes) -> ParsedFile:
    """Check a v1 file completely and return its header and codes.

    Every byte is covered by a CRC32; sizes are checked against the grid before anything is
    allocated or inflated; nothing may follow the last section.

    Parameters
    ----------
    data : bytes-like
        The whole file.

    Raises
    ------
    PolicyFormatError
        Naming what is wrong: magic, version, truncation, CRC, size, flags, content.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise PolicyFormatError(f"a policy file is bytes, got {type(data).__name__}")
    data = memoryview(data).cast("B")
    if len(data) < 8:
        raise PolicyFormatError(f"truncated: {len(data)} bytes, a v1 file starts with 8")
    magic, version, header_size = struct.unpack_from("<4sHH", data)
    if magic != MAGIC:
        raise PolicyFormatError(
            f"not a driftnav policy file: magic {bytes(magic)!r}, expected {MAGIC!r}"
        )
    if version != VERSION:
        raise PolicyFormatError(
            f"policy format version {version} is not supported; this reader knows v{VERSION}"
        )
    if header_size != HEADER_SIZE:
        raise PolicyFormatError(f"header size {header_size} does not match v1's {HEADER_SIZE}")
    if len(data) < HEADER_SIZE:
        raise PolicyFormatError(
            f"truncated: {len(data)} bytes, the v1 header alone is {HEADER_SIZE}"
        )
    _check_crc(zlib.crc32(data[: _HEADER.size]), data[_HEADER.size : HEADER_SIZE], "header")
    meta = _parse_header(data)
    cells = meta.grid.cells
    offset = HEADER_SIZE
    payloads = []
    for index, tag in enumerate(SECTION_TAGS):
        where = f"section {index + 1} of {len(SECTION_TAGS)} ({tag.decode()}) at byte {offset}"
        if len(data) - offset < SECTION_HEADER_SIZE:
            raise PolicyFormatError(
                f"truncated: {where} needs a {SECTION_HEADER_SIZE}-byte header, "
                f"{len(data) - offset} bytes remain"
            )
        head = data[offset : offset + _SECTION.size]
        found, flags, reserved, raw_length, stored_length = _SECTION.unpack(head)
        start = offset + SECTION_HEADER_SIZE
        if len(data) - start < stored_length:
            raise PolicyFormatError(
                f"truncated: {where} claims {stored_length} stored bytes, "
                f"{len(data) - start} remain"
            )
        stored = data[start : start + stored_length]
        crc = zlib.crc32(stored, zlib.crc32(head))
        _check_crc(crc, data[offset + _SECTION.size : start], where)
        if found != tag:
            raise PolicyFormatError(f"{where} has tag {bytes(found)!r}, expected {tag!r}")
        if reserved != bytes(3):
            raise PolicyFormatError(f"{where}: reserved bytes must be zero")
        allowed = FLAG_ZLIB | (FLAG_DELTA if tag in _TIME_TAGS else 0)
        if flags & ~allowed:
            raise PolicyFormatError(f"{where}: unknown flags 0x{flags:02x}")
        expected = _raw_length(tag, cells)
        if raw_length != expected:
            raise PolicyFormatError(
                f"{where}: raw length {raw_length} does not match the {meta.grid.ny} × "
                f"{meta.grid.nx} grid ({expected} bytes)"
            )
        raw = _inflate(stored, expected, where) if flags & FLAG_ZLIB else bytes(stored)
        if len(raw) != expected:
            raise PolicyFormatError(f"{where}: payload is {len(raw)} bytes, expected {expected}")
        if tag in _TIME_TAGS:
            codes = _codes_from_le(raw)
            payloads.append(_delta_decode(codes, meta.grid.nx) if flags & FLAG_DELTA else codes)
        else:
            payloads.append(raw)
        offset = start + stored_length
    if offset != len(data):
        raise PolicyFormatError(
            f"{len(data) - offset} bytes of trailing data after the last section (byte {offset})"
        )
    v_shore, v_center, heading, safe = payloads
    _check_heading(heading, meta.grid.nx)
    _check_safe(safe, cells)
    return ParsedFile(meta, v_shore, v_center, heading, safe)


def _check_crc(crc: int, stored: memoryview, where: str) -> None:
    (expected,) = _CRC.unpack(stored)
    if crc != expected:
        raise PolicyFormatError(
            f"{where}: CRC32 mismatch (stored 0x{expected:08x}, computed 0x{crc:08x}); "
            "the file is corrupted"
        )


def _parse_header(data: memoryview) -> PolicyMeta:
    fields = _HEADER.unpack_from(data)
    epsg, nx, ny, x0, y0, dx, dy, center_s, shore_s, a_max, b_max, a_push = fields[3:15]
    start, end, created_us, kind, reserved, n_sections = fields[15:21]
    names = fields[21:]
    if n_sections != len(SECTION_TAGS):
        raise PolicyFormatError(
            f"header lists {n_sections} sections, v1 has exactly {len(SECTION_TAGS)}"
        )
    if reserved:
        raise PolicyFormatError(f"header: reserved byte 113 must be zero, got {reserved}")
    if kind >= len(_VALIDITY_CODES):
        raise PolicyFormatError(f"header: unknown validity kind code {kind}")
    texts = [_unpack_name(raw, name) for raw, name in zip(names, NAME_BYTES, strict=True)]
    try:
        created = _EPOCH + created_us * _MICROSECOND
    except OverflowError as e:
        raise PolicyFormatError(f"header: creation time {created_us} µs is out of range") from e
    try:
        meta = PolicyMeta(
            grid=GridRef(epsg, x0, y0, dx, dy, nx, ny),
            a_max=a_max,
            b_max=b_max,
            a_push=a_push,
            validity=Validity(_VALIDITY_CODES[kind], start, end),
            window=texts[0],
            path_choice=texts[1],
            mission=texts[2],
            created=created,
            center_s=center_s,
            shore_s=shore_s,
        )
    except InvalidInput as e:
        raise PolicyFormatError(f"header: {e}") from e
    return meta


def _inflate(stored: memoryview, expected: int, where: str) -> bytes:
    """Inflate at most ``expected`` bytes: a zlib bomb cannot grow past the grid's size."""
    inflater = zlib.decompressobj()
    try:
        raw = inflater.decompress(stored, expected)
    except zlib.error as e:
        raise PolicyFormatError(f"{where}: zlib stream is corrupt ({e})") from e
    if not inflater.eof or inflater.unconsumed_tail or inflater.unused_data:
        raise PolicyFormatError(f"{where}: zlib stream does not end after {expected} bytes")
    return raw


_UNDEFINED_MASK = bytes(1 if b == HEADING_UNDEFINED & 0xFF else 0 for b in range(256))
_ZERO_MASK = bytes(1 if b == 0 else 0 for b in range(256))


def _check_heading(heading: bytes, nx: int) -> None:
    """Both components undefined or neither, and no defined (0, 0) pair."""
    east, north = heading[0::2], heading[1::2]
    undefined = east.translate(_UNDEFINED_MASK) == north.translate(_UNDEFINED_MASK)
    zero = int.from_bytes(east.translate(_ZERO_MASK)) & int.from_bytes(north.translate(_ZERO_MASK))
    if undefined and not zero:
        return
    for k in range(len(east)):
        e, n = (c - 256 if c > 127 else c for c in (east[k], north[k]))
        if (e == HEADING_UNDEFINED) != (n == HEADING_UNDEFINED) or e == n == 0:
            raise PolicyFormatError(
                f"section HEAD: cell row {k // nx}, col {k % nx} holds ({e}, {n}), neither a "
                f"direction nor the undefined pair ({HEADING_UNDEFINED}, {HEADING_UNDEFINED})"
            )


def _check_safe(safe: bytes, cells: int) -> None:
    if cells % 8 and safe[-1] >> (cells % 8):
        raise PolicyFormatError("section SAFE: padding bits after the last cell must be zero")
