"""Input checks shared across the core (grid, geometry, flows, previews, the solvers).

They sit below every module that uses them, so the grid and the geometry need nothing from
the solvers' package ``app.core.reach``. Each raises a subclass of
:class:`app.core.errors.InvalidInput` naming the argument and what is wrong with it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.core.errors import InvalidInput, InvalidSpacing
from app.core.onboard.format import NAME_BYTES

__all__ = ["check_name", "parse_spacing", "positive_finite"]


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


def check_name(value: Any, what: str) -> str:
    """A mission, window or path-choice name that fits the policy file header."""
    limit = NAME_BYTES[what]
    if not isinstance(value, str) or not value.strip() or "\0" in value:
        raise InvalidInput(f"{what} name must be a non-empty string without NUL, got {value!r}")
    if len(value.encode("utf-8")) > limit:
        raise InvalidInput(f"{what} name {value!r} is longer than {limit} bytes in UTF-8")
    return value
