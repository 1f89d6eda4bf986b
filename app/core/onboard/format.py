"""Policy file format v1: byte layout, header fields and every container check.

Plain standard library, so the numpy codec (:mod:`app.core.policyfile`) and the on-board
decoder share one definition of the layout and one set of checks. ``docs/policy-format.md``
describes the same layout byte by byte for firmware authors.

A file is a 248-byte fixed header (with its own CRC32) followed by four sections in a fixed
order, each a 20-byte section header and a payload that is optionally row-delta filtered and
zlib compressed. Arrays are row-major ``[row, col] = [y, x]`` with row 0 the southern-most.

The modules, by concern: :mod:`~app.core.onboard.header` (the layout's constants and the
header's fields, checked), :mod:`~app.core.onboard.codec` (payload encodings: time codes, row
deltas, names, the heading and safe-set checks); :func:`build` and :func:`parse` lay out and
check whole files here. Every name is importable from ``app.core.onboard.format``.
"""

from __future__ import annotations

import hashlib
import struct
import zlib
from array import array
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from app.core.errors import InvalidInput, PolicyFormatError
from app.core.onboard.codec import check_heading as _check_heading
from app.core.onboard.codec import check_safe as _check_safe
from app.core.onboard.codec import codes_from_le as _codes_from_le
from app.core.onboard.codec import codes_to_le as _codes_to_le
from app.core.onboard.codec import decode_time
from app.core.onboard.codec import delta_decode as _delta_decode
from app.core.onboard.codec import delta_encode as _delta_encode
from app.core.onboard.codec import pack_name as _pack_name
from app.core.onboard.codec import raw_length as _raw_length
from app.core.onboard.codec import unpack_name as _unpack_name
from app.core.onboard.header import CRC as _CRC
from app.core.onboard.header import (
    FLAG_DELTA,
    FLAG_ZLIB,
    HEADER_SIZE,
    HEADING_SCALE,
    HEADING_UNDEFINED,
    MAGIC,
    MAX_CELLS,
    NAME_BYTES,
    SECTION_HEADER_SIZE,
    SECTION_TAGS,
    TIME_INF,
    TIME_MAX_CODE,
    TIME_SCALE,
    VALIDITY_PERIODS,
    VERSION,
    GridRef,
    PolicyMeta,
    Validity,
    check_speeds,
)
from app.core.onboard.header import HEADER as _HEADER
from app.core.onboard.header import SECTION as _SECTION
from app.core.onboard.header import TIME_TAGS as _TIME_TAGS
from app.core.onboard.header import VALIDITY_CODES as _VALIDITY_CODES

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


_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


_MICROSECOND = timedelta(microseconds=1)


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
