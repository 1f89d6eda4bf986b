"""Validated, normalized input of a minimum-time-to-reach solve.

Both solvers receive a :class:`ReachProblem`, so input checking is written once. Arrays are
indexed ``[row, col] = [y, x]`` with row 0 the southern-most row; ``u`` is the x (east) and
``v`` the y (north) component of the current in m/s; lengths are metres, times seconds.

Sets (target, obstacle) are given either as boolean masks or as signed distance functions in
metres (negative inside). A signed distance lets both solvers place the set boundary inside a
cell; a mask is converted with a Euclidean distance transform and is accurate to about half a
cell.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from app.core.checks import parse_spacing, positive_finite
from app.core.errors import (
    EmptyTarget,
    InvalidArray,
    InvalidFlow,
    InvalidInput,
    InvalidSpeed,
    TargetInObstacle,
)

__all__ = [
    "Progress",
    "ReachProblem",
    "mask_to_signed_distance",
]

Progress = Callable[[float], None]
"""Called with the fraction of the solve done, in ``[0, 1]``."""


@dataclass(frozen=True)
class ReachProblem:
    """A checked MTTR problem for ``ẋ = w(x) + a``, ``|a| ≤ speed``.

    Attributes
    ----------
    target_sdf, obstacle_sdf : ndarray of float64, shape (ny, nx)
        Signed distance to the set boundary in metres, negative inside. ``obstacle_sdf`` is
        ``+inf`` everywhere when there is no obstacle.
    u, v : ndarray of float64, shape (ny, nx)
        Current, m/s, C-contiguous.
    speed : float
        Controlled speed through the water, m/s.
    dx, dy : float
        Cell size along x (columns) and y (rows), metres.
    horizon : float
        Largest time of interest in seconds; times beyond it are reported as ``inf``.
    """

    target_sdf: np.ndarray
    obstacle_sdf: np.ndarray
    u: np.ndarray
    v: np.ndarray
    speed: float
    dx: float
    dy: float
    horizon: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.u.shape

    @property
    def target(self) -> np.ndarray:
        """Boolean mask of target cells."""
        return self.target_sdf <= 0.0

    @property
    def obstacle(self) -> np.ndarray:
        """Boolean mask of obstacle cells."""
        return self.obstacle_sdf <= 0.0

    @classmethod
    def build(
        cls,
        target: np.ndarray,
        u: np.ndarray,
        v: np.ndarray,
        speed: float,
        spacing: float | tuple[float, float],
        *,
        obstacle: np.ndarray | None = None,
        horizon: float | None = None,
    ) -> ReachProblem:
        """Check every argument and return the normalized problem.

        Raises a subclass of :class:`app.core.errors.InvalidInput` naming what is wrong.
        """
        u = _flow_component(u, "u")
        v = _flow_component(v, "v")
        if u.shape != v.shape:
            raise InvalidFlow(f"u has shape {u.shape} but v has shape {v.shape}; they must match")
        shape = u.shape
        dx, dy = parse_spacing(spacing)
        speed = positive_finite(speed, "speed", InvalidSpeed, "m/s")
        if horizon is None:
            horizon = math.inf
        else:
            try:
                horizon = float(horizon)
            except (TypeError, ValueError):
                raise InvalidInput(
                    f"horizon must be a number of seconds, got {horizon!r}"
                ) from None
            if not horizon > 0:
                raise InvalidInput(f"horizon must be > 0 s, got {horizon}")
        target_sdf = _set_distance(target, "target", shape, dx, dy)
        if not np.any(target_sdf <= 0.0):
            raise EmptyTarget("target has no cell: nothing can be reached")
        if obstacle is None:
            obstacle_sdf = np.full(shape, np.inf)
        else:
            obstacle_sdf = _set_distance(obstacle, "obstacle", shape, dx, dy)
            overlap = int(np.count_nonzero((target_sdf <= 0.0) & (obstacle_sdf <= 0.0)))
            if overlap:
                raise TargetInObstacle(
                    f"{overlap} target cell(s) lie inside the obstacle; "
                    "remove the obstacle from the target first"
                )
        return cls(target_sdf, obstacle_sdf, u, v, speed, dx, dy, horizon)


def mask_to_signed_distance(mask: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Signed distance (m, negative inside) of a boolean mask, boundary half a cell out.

    The boundary of a rasterized set lies between its cells, so every cell centre inside is at
    least half a cell from it and every centre outside likewise.
    """
    mask = np.asarray(mask, dtype=bool)
    half = 0.5 * min(dx, dy)
    if mask.all():
        return np.full(mask.shape, -np.inf)
    outside = ndimage.distance_transform_edt(~mask, sampling=(dy, dx)) - half
    if not mask.any():
        return outside
    inside = ndimage.distance_transform_edt(mask, sampling=(dy, dx)) - half
    return np.where(mask, -inside, outside)


def _flow_component(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2:
        raise InvalidArray(f"{name} must be a 2-D array (ny, nx), got {a.ndim}-D")
    if min(a.shape) < 3:
        raise InvalidArray(f"{name} has shape {a.shape}; the grid needs at least 3 × 3 cells")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise InvalidArray(f"{name} must hold real numbers (m/s), got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InvalidFlow(
            f"{name} has {int(bad.sum())} non-finite value(s) (NaN or inf), "
            f"first at [row {row}, col {col}]"
        )
    return a


def _set_distance(
    a: np.ndarray, name: str, shape: tuple[int, int], dx: float, dy: float
) -> np.ndarray:
    a = np.asarray(a)
    if a.shape != shape:
        raise InvalidArray(f"{name} has shape {a.shape} but the flow has shape {shape}")
    if a.dtype == bool:
        return mask_to_signed_distance(a, dx, dy)
    if not np.issubdtype(a.dtype, np.floating):
        raise InvalidArray(
            f"{name} must be a boolean mask or a float signed distance in metres, got dtype {a.dtype}"
        )
    a = np.ascontiguousarray(a, dtype=np.float64)
    if np.isnan(a).any():
        raise InvalidArray(f"{name} signed distance contains NaN")
    return a
