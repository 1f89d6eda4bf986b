"""Input checks shared across the core (grid, geometry, flows, previews, the solvers).

They sit below every module that uses them, so the grid and the geometry need nothing from
the solvers' package ``app.core.reach``. Each raises a subclass of
:class:`app.core.errors.InvalidInput` naming the argument and what is wrong with it.
"""

from __future__ import annotations

import math

import numpy as np

from app.core.errors import InvalidInput, InvalidSpacing

__all__ = ["parse_spacing", "positive_finite"]


def parse_spacing(spacing: float | tuple[float, float]) -> tuple[float, float]:
    """``(dx, dy)`` in metres from one cell size or a pair, each a finite number > 0."""
    if np.ndim(spacing) == 0:
        d = positive_finite(spacing, "spacing", InvalidSpacing, "m")
        return d, d
    if np.ndim(spacing) != 1 or len(spacing) != 2:
        raise InvalidSpacing(
            f"spacing must be a number or a pair (dx, dy) in metres, got {spacing!r}"
        )
    return (
        positive_finite(spacing[0], "spacing dx", InvalidSpacing, "m"),
        positive_finite(spacing[1], "spacing dy", InvalidSpacing, "m"),
    )


def positive_finite(x: float, name: str, error: type[InvalidInput], unit: str) -> float:
    """``x`` as a float, or ``error`` saying that ``name`` must be a finite number > 0 ``unit``."""
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number in {unit}, got {x!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise error(f"{name} must be a finite number > 0 {unit}, got {value}")
    return value
