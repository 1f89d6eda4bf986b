"""Policy file format v1, the layout's constants and the header's fields: magic, version and
limits, time and heading codes, section tags and flags, the fixed struct layouts, and the
checked header values :class:`GridRef`, :class:`Validity`, :class:`PolicyMeta`
(:mod:`app.core.onboard.format`). Standard library only."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from datetime import UTC, datetime

from app.core.errors import InvalidInput
from app.core.onboard.utm import utm_zone

__all__ = [
    "CRC",
    "FLAG_DELTA",
    "FLAG_ZLIB",
    "HEADER",
    "HEADER_SIZE",
    "HEADING_SCALE",
    "HEADING_UNDEFINED",
    "MAGIC",
    "MAX_CELLS",
    "NAME_BYTES",
    "SECTION",
    "SECTION_HEADER_SIZE",
    "SECTION_TAGS",
    "TIME_INF",
    "TIME_MAX_CODE",
    "TIME_SCALE",
    "TIME_TAGS",
    "VALIDITY_CODES",
    "VALIDITY_PERIODS",
    "VERSION",
    "GridRef",
    "PolicyMeta",
    "Validity",
    "check_speeds",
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


TIME_TAGS = (b"VSHR", b"VCTR")


VALIDITY_PERIODS = {"time_of_day": 86400.0, "tidal_phase": 360.0}
"""Validity kinds and the length of their cycle: UTC seconds of the day, tidal phase degrees."""


VALIDITY_CODES = tuple(VALIDITY_PERIODS)


NAME_BYTES = {"window": 32, "path_choice": 32, "mission": 64}
"""UTF-8 bytes available to each name in the header (NUL padded)."""


HEADER = struct.Struct("<4sHHIHH11dqBBH32s32s64s")


CRC = struct.Struct("<I")


SECTION = struct.Struct("<4sB3sII")


HEADER_SIZE = HEADER.size + CRC.size


SECTION_HEADER_SIZE = SECTION.size + CRC.size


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
            raise InvalidInput(f"validity kind must be one of {VALIDITY_CODES}, got {self.kind!r}")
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
