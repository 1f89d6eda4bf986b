"""Policy file format v1, the payload encodings: time codes, little-endian uint16 arrays and
their row deltas, NUL-padded names, and the content checks of the heading and safe-set
sections (:mod:`app.core.onboard.format`). Standard library only."""

from __future__ import annotations

import math
import sys
from array import array
from itertools import accumulate

from app.core.errors import PolicyFormatError
from app.core.onboard.header import HEADING_UNDEFINED, TIME_INF, TIME_SCALE

__all__ = [
    "check_heading",
    "check_safe",
    "codes_from_le",
    "codes_to_le",
    "decode_time",
    "delta_decode",
    "delta_encode",
    "pack_name",
    "raw_length",
    "unpack_name",
]


def decode_time(code: int) -> float:
    """Seconds represented by a time code: ``code / 10``, or ``inf`` for ``TIME_INF``."""
    return math.inf if code == TIME_INF else code / TIME_SCALE


def raw_length(tag: bytes, cells: int) -> int:
    """Uncompressed payload size: 2 bytes per cell, or one bit per cell for SAFE."""
    return (cells + 7) // 8 if tag == b"SAFE" else 2 * cells


def codes_from_le(raw: bytes) -> array:
    codes = array("H", raw)
    if sys.byteorder == "big":
        codes.byteswap()
    return codes


def codes_to_le(codes: array) -> bytes:
    if sys.byteorder == "big":
        codes = array("H", codes)
        codes.byteswap()
    return codes.tobytes()


def delta_encode(codes: array, nx: int) -> array:
    previous = array("H", [0]) + codes[:-1]
    previous[::nx] = array("H", [0]) * (len(codes) // nx)
    return array("H", [(c - p) & 0xFFFF for c, p in zip(codes, previous, strict=True)])


def delta_decode(deltas: array, nx: int) -> array:
    codes = array("H")
    for start in range(0, len(deltas), nx):
        codes.extend(c & 0xFFFF for c in accumulate(deltas[start : start + nx]))
    return codes


def pack_name(value: str, limit: int) -> bytes:
    return value.encode("utf-8").ljust(limit, b"\0")


def unpack_name(raw: bytes, name: str) -> str:
    text, _, padding = raw.partition(b"\0")
    if padding.strip(b"\0"):
        raise PolicyFormatError(f"header: {name} has bytes after its NUL terminator")
    try:
        return text.decode("utf-8")
    except UnicodeDecodeError as e:
        raise PolicyFormatError(f"header: {name} is not valid UTF-8 ({e.reason})") from e


_UNDEFINED_MASK = bytes(1 if b == HEADING_UNDEFINED & 0xFF else 0 for b in range(256))


_ZERO_MASK = bytes(1 if b == 0 else 0 for b in range(256))


def check_heading(heading: bytes, nx: int) -> None:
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


def check_safe(safe: bytes, cells: int) -> None:
    if cells % 8 and safe[-1] >> (cells % 8):
        raise PolicyFormatError("section SAFE: padding bits after the last cell must be zero")
