"""A decoded policy as plain arrays, and the conservative lookups the controller makes.

Values between cell centres are bilinear in the four surrounding cells. Where the stencil
touches missing information the lookup assumes danger:

- ``V_shore``: if any corner is ∞ the minimum of the finite corners (∞ only if all four are);
  a time to the shore is never overstated.
- ``V_center``: ∞ if any corner is ∞; a time to the centre is never understated.
- safe set C: a position is safe only if all four corners are.
- outside the hull of the cell centres: ``V_shore = 0``, ``V_center = ∞``, not safe, no
  heading, so the position is in the danger region.
"""

from __future__ import annotations

import math
from array import array

from app.core.onboard.format import (
    HEADING_UNDEFINED,
    TIME_INF,
    ParsedFile,
    PolicyMeta,
    decode_time,
    parse,
    policy_id,
)

__all__ = ["OnboardPolicy"]

_MIN_HEADING_NORM = 1e-6
"""Below this the interpolated heading vector is taken as undefined (opposite corners cancel)."""


class OnboardPolicy:
    """One policy file decoded without numpy: header plus code arrays, row-major.

    Attributes
    ----------
    meta : PolicyMeta
        Georeference, thresholds, speeds, validity and names.
    id : str
        SHA-256 of the file, hex.
    v_shore, v_center : array('H'), length ny·nx
        Time codes (tenths of a second, ``0xFFFF`` = ∞), cell ``[j, i]`` at ``j·nx + i``.
    heading : array('b'), length 2·ny·nx
        ``(east, north)`` int8 pairs ×127, ``(−128, −128)`` where undefined.
    safe : bytes
        Safe-set bit plane: cell ``k`` is bit ``k % 8`` of byte ``k // 8``.
    """

    __slots__ = ("heading", "id", "meta", "safe", "v_center", "v_shore")

    def __init__(self, parsed: ParsedFile, file_id: str) -> None:
        self.meta: PolicyMeta = parsed.meta
        self.id = file_id
        self.v_shore: array = parsed.v_shore
        self.v_center: array = parsed.v_center
        self.heading = array("b", parsed.heading)
        self.safe: bytes = parsed.safe

    @classmethod
    def decode(cls, data: bytes) -> OnboardPolicy:
        """Decode and check a v1 policy file (raises ``PolicyFormatError``)."""
        return cls(parse(data), policy_id(bytes(data)))

    # Cells ---------------------------------------------------------------------------------

    def cell_v_shore(self, j: int, i: int) -> float:
        """``V_shore`` of cell ``[j, i]``, seconds (``inf`` if never pushed ashore)."""
        return decode_time(self.v_shore[self._index(j, i)])

    def cell_v_center(self, j: int, i: int) -> float:
        """``V_center`` of cell ``[j, i]``, seconds (``inf`` if the centre is unreachable)."""
        return decode_time(self.v_center[self._index(j, i)])

    def cell_safe(self, j: int, i: int) -> bool:
        """Whether cell ``[j, i]`` belongs to the safe set C (outside ``T_shore``)."""
        return self._safe(self._index(j, i))

    def cell_heading(self, j: int, i: int) -> tuple[float, float] | None:
        """Unit heading (east, north) of cell ``[j, i]``, or None where it is undefined."""
        return self._heading(self._index(j, i))

    # Positions ---------------------------------------------------------------------------

    def covers(self, x: float, y: float) -> bool:
        """Whether ``(x, y)`` is on the grid: inside the hull of the cell centres, where the
        lookups interpolate (False for NaN). The controller takes a fix elsewhere as lost."""
        return self._stencil(x, y) is not None

    def v_shore_at(self, x: float, y: float) -> float:
        """Conservative ``V_shore`` at metric ``(x, y)``, seconds; 0 outside the grid."""
        stencil = self._stencil(x, y)
        if stencil is None:
            return 0.0
        times = [decode_time(self.v_shore[k]) for k in stencil[0]]
        if math.inf in times:
            return min(times)
        return _weighted(times, stencil[1])

    def v_center_at(self, x: float, y: float) -> float:
        """Conservative ``V_center`` at metric ``(x, y)``, seconds; ∞ outside the grid."""
        stencil = self._stencil(x, y)
        if stencil is None:
            return math.inf
        codes = [self.v_center[k] for k in stencil[0]]
        if TIME_INF in codes:
            return math.inf
        return _weighted([decode_time(c) for c in codes], stencil[1])

    def safe_at(self, x: float, y: float) -> bool:
        """Whether ``(x, y)`` is in C: all four surrounding cells are safe."""
        stencil = self._stencil(x, y)
        return stencil is not None and all(self._safe(k) for k in stencil[0])

    def heading_at(self, x: float, y: float) -> tuple[float, float] | None:
        """Heading L*(x) at ``(x, y)``: bilinear over the corners that have one, normalized.

        Returns None outside the grid, where no corner has a heading, or where the weighted
        corner headings cancel; the controller then holds its last bearing for a bounded time.
        """
        stencil = self._stencil(x, y)
        if stencil is None:
            return None
        hx = hy = 0.0
        for k, w in zip(*stencil, strict=True):
            corner = self._heading(k)
            if corner is not None:
                hx += w * corner[0]
                hy += w * corner[1]
        norm = math.sqrt(hx * hx + hy * hy)
        if norm < _MIN_HEADING_NORM:
            return None
        return hx / norm, hy / norm

    def in_target(self, x: float, y: float) -> bool:
        """``x ∈ L = {V_center ≤ center_s} ∩ C``."""
        return self.v_center_at(x, y) <= self.meta.center_s and self.safe_at(x, y)

    def in_danger(self, x: float, y: float) -> bool:
        """``x ∈ D = {V_shore ≤ shore_s} \\ L``."""
        return self.v_shore_at(x, y) <= self.meta.shore_s and not self.in_target(x, y)

    # Internals ---------------------------------------------------------------------------

    def _index(self, j: int, i: int) -> int:
        grid = self.meta.grid
        if not (0 <= j < grid.ny and 0 <= i < grid.nx):
            raise IndexError(f"cell [{j}, {i}] is outside the {grid.ny} × {grid.nx} grid")
        return j * grid.nx + i

    def _safe(self, k: int) -> bool:
        return bool(self.safe[k >> 3] >> (k & 7) & 1)

    def _heading(self, k: int) -> tuple[float, float] | None:
        east, north = self.heading[2 * k], self.heading[2 * k + 1]
        if east == HEADING_UNDEFINED:
            return None
        norm = math.sqrt(east * east + north * north)
        return east / norm, north / norm

    def _stencil(self, x: float, y: float) -> tuple[list[int], list[float]] | None:
        """Row-major indices and bilinear weights of the 2×2 cells around ``(x, y)``.

        None outside the hull of the cell centres (and for NaN positions).
        """
        grid = self.meta.grid
        fx = (x - grid.x0) / grid.dx
        fy = (y - grid.y0) / grid.dy
        if not (0.0 <= fx <= grid.nx - 1 and 0.0 <= fy <= grid.ny - 1):
            return None
        i = min(int(fx), grid.nx - 2)
        j = min(int(fy), grid.ny - 2)
        tx, ty = fx - i, fy - j
        k = j * grid.nx + i
        indices = [k, k + 1, k + grid.nx, k + grid.nx + 1]
        weights = [(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty]
        return indices, weights


def _weighted(values: list[float], weights: list[float]) -> float:
    return sum(v * w for v, w in zip(values, weights, strict=True))
