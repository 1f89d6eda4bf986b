"""The synthetic current's result and building blocks: :class:`StreamFlow` (a stream function
on the cell corners and its current), the face and cell fields of the staggered grid, and the
checks of a water mask, a number or a per-cell field (:mod:`app.core.flow.synthetic`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.core.errors import InvalidArray, InvalidFlow, InvalidInput

__all__ = [
    "EIGHT",
    "StreamFlow",
    "cell_field",
    "face_means",
    "face_psi_differences",
    "finite",
    "flow_number",
    "positive",
    "water_mask",
]


EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class StreamFlow:
    """A current on a grid whose discharge is divergence-free, and its stream function.

    Attributes
    ----------
    psi : ndarray of float64, shape (ny + 1, nx + 1)
        Stream function on cell corners, m²/s per metre of ``reference_depth`` (with uniform
        depth: the discharge per metre of depth).
    u, v : ndarray of float64, shape (ny, nx)
        Cell-centre current, m/s; exactly zero on land cells.
    dx, dy : float
        Cell size along x (columns) and y (rows), metres.
    depth : ndarray of float64, shape (ny, nx), or None
        Water depth per cell, m, ``reference_depth`` on land; None: uniform
        ``reference_depth`` (the flow was given no depth field).
    reference_depth : float
        ``h_ref``, m: the unit discharge is ``h_ref`` times the differences of ``psi``.
    """

    psi: np.ndarray
    u: np.ndarray
    v: np.ndarray
    dx: float
    dy: float
    depth: np.ndarray | None = None
    reference_depth: float = 1.0

    @classmethod
    def from_psi(
        cls,
        psi: np.ndarray,
        dx: float,
        dy: float,
        depth: np.ndarray | None = None,
        reference_depth: float = 1.0,
    ) -> StreamFlow:
        """Derive the cell-centre current from corner values of the stream function.

        With ``depth`` (cells, m; ``reference_depth`` on land) the velocity is the discharge
        over the depth; without, the depth is uniform and ``u = ∂ψ/∂y``, ``v = −∂ψ/∂x``.
        """
        qx, qy = face_psi_differences(psi, dx, dy)
        u = 0.5 * (qx[:, :-1] + qx[:, 1:])
        v = 0.5 * (qy[:-1, :] + qy[1:, :])
        if depth is not None:
            ratio = reference_depth / depth
            u, v = u * ratio, v * ratio
        return cls(psi, u, v, dx, dy, depth, reference_depth)

    def face_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Normal velocity on cell faces, m/s: ``u_face (ny, nx + 1)``, ``v_face (ny + 1, nx)``.

        ``u_face[j, I]`` crosses the face between cells ``[j, I − 1]`` and ``[j, I]``;
        ``v_face[J, i]`` the face between cells ``[J − 1, i]`` and ``[J, i]``.
        """
        qx, qy = face_psi_differences(self.psi, self.dx, self.dy)
        if self.depth is None:
            return qx, qy
        hx, hy = face_means(self.depth)
        return qx * (self.reference_depth / hx), qy * (self.reference_depth / hy)

    def face_discharges(self) -> tuple[np.ndarray, np.ndarray]:
        """Normal unit discharge on cell faces, m²/s (velocity times depth), shaped and
        indexed as :meth:`face_velocities`; its discrete divergence is zero in every cell."""
        qx, qy = face_psi_differences(self.psi, self.dx, self.dy)
        return qx * self.reference_depth, qy * self.reference_depth

    def scaled(self, factor: float) -> StreamFlow:
        """The same flow pattern carrying ``factor`` times the discharge.

        The solve is linear in the discharge, so a flow built for 1 m³/s serves every tidal
        window: ``unit.scaled(tide.at(t))``.
        """
        factor = float(factor)
        if not math.isfinite(factor):
            raise InvalidFlow(f"scale factor must be finite, got {factor}")
        return StreamFlow(
            self.psi * factor,
            self.u * factor,
            self.v * factor,
            self.dx,
            self.dy,
            self.depth,
            self.reference_depth,
        )


def flow_number(x: float, name: str, unit: str) -> float:
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise InvalidFlow(f"{name} must be a number {unit}, got {x!r}") from None
    if not math.isfinite(value):
        raise InvalidFlow(f"{name} must be a finite number {unit}, got {value}")
    return value


def cell_field(values: np.ndarray, water: np.ndarray, name: str, unit: str) -> np.ndarray:
    """A per-cell array, checked finite and > 0 on every water cell."""
    try:
        field = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise InvalidFlow(f"{name} must be an array of numbers ({unit})") from None
    if field.shape != water.shape:
        raise InvalidFlow(f"{name} has shape {field.shape}; the water mask has {water.shape}")
    bad = water & ~(np.isfinite(field) & (field > 0))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InvalidFlow(
            f"{name} must be a finite number > 0 {unit} on every water cell; {int(bad.sum())} "
            f"are not, e.g. {field[row, col]} at (row {row}, col {col})"
        )
    return field


def face_means(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the two cells of each face (``(ny, nx + 1)`` x-faces, ``(ny + 1, nx)``
    y-faces); a face on the grid edge takes its one cell's value."""
    fx = np.concatenate([cells[:, :1], 0.5 * (cells[:, :-1] + cells[:, 1:]), cells[:, -1:]], 1)
    fy = np.concatenate([cells[:1], 0.5 * (cells[:-1] + cells[1:]), cells[-1:]], 0)
    return fx, fy


def face_psi_differences(psi: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    # ∂ψ/∂y along an x-face, −∂ψ/∂x along a y-face: the velocity at the reference depth.
    return np.diff(psi, axis=0) / dy, -np.diff(psi, axis=1) / dx


def water_mask(water: np.ndarray) -> np.ndarray:
    water = np.asarray(water)
    if water.ndim != 2 or water.dtype != bool:
        raise InvalidArray(
            f"water must be a 2-D boolean mask (ny, nx), got {water.ndim}-D {water.dtype}"
        )
    if min(water.shape) < 3:
        raise InvalidArray(f"water has shape {water.shape}; the grid needs at least 3 × 3 cells")
    if not water.any():
        raise InvalidArray("water mask has no water cell")
    return water


def finite(x: float, name: str, unit: str) -> float:
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be a number ({unit}), got {x!r}") from None
    if not math.isfinite(value):
        raise InvalidInput(f"{name} must be a finite number ({unit}), got {value}")
    return value


def positive(x: float, name: str, unit: str) -> float:
    value = finite(x, name, unit)
    if value <= 0:
        raise InvalidInput(f"{name} must be > 0 {unit}, got {value}")
    return value
