"""What every request and response body of /api/v1 is built from: names, row ids, the one
number check, and the base classes of request (``_In``) and response (``_Out``) bodies."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Path, Query
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    WrapValidator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from app.core.errors import InvalidInput
from app.core.flow.tide import format_epoch, parse_epoch
from app.core.spec import check_path_name

NO_CONTROL = r"^[^\x00-\x1f\x7f]*$"


def _addressable(value: str) -> str:
    try:
        return check_path_name(value)
    except InvalidInput as error:
        raise PydanticCustomError("unaddressable_name", str(error)) from None


Name = Annotated[
    str,
    Field(min_length=1, max_length=32, pattern=NO_CONTROL),
    AfterValidator(_addressable),
]
"""A path-choice or window name: what a URL path addresses (``check_path_name``, NFC)."""
MissionName = Annotated[str, Field(min_length=1, max_length=64, pattern=NO_CONTROL)]
Title = Annotated[str, Field(max_length=200, pattern=NO_CONTROL)]
GeoJSON = dict[str, Any]
MAX_ROW_ID = 2**31 - 1
"""Record ids are 32-bit integers (PostgreSQL ``integer`` columns). An id outside that range is
refused (422) before it reaches a database that could not compare or store it (SQLite raised
OverflowError, a 500); one inside it that names no record is a 404."""
_ID = {"ge": -MAX_ROW_ID - 1, "le": MAX_ROW_ID}
RowId = Annotated[int, Field(**_ID)]
PathId = Annotated[int, Path(**_ID)]
QueryId = Annotated[int | None, Query(**_ID)]


MAX_UNKNOWN_FIELDS = 10
"""Unknown fields named one by one; past this many a body is refused in one error before any
field is validated, so the work and the answer do not grow with the number of keys sent."""
MAX_NAMES = 100
"""Most names one request lists (windows, path choices, regions of a path choice)."""


def _shown(bound: float) -> str:
    return f"{int(bound):,}" if float(bound).is_integer() and abs(bound) < 1e15 else f"{bound:g}"


def number(
    unit: str,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    strict: bool = False,
    **field: Any,
) -> Any:
    """A float field that must be finite and inside a physical range: the one number check
    of every request schema. A refusal is one sentence in the product's words (the 422 reads
    "resolution_m must be a finite number of metres from 0.01 to 10,000, got 1e-320"); the
    range is in the OpenAPI schema as ``minimum``/``maximum`` (or their exclusive forms)."""
    if (ge is None) == (gt is None) or (le is None) == (lt is None):
        raise TypeError("number() takes one lower bound (ge or gt) and one upper (le or lt)")
    if ge is not None:
        span = f"from {_shown(ge)} to {_shown(le)}" if le is not None else (
            f"from {_shown(ge)} to below {_shown(lt)}"
        )  # fmt: skip
    else:
        span = f"greater than {_shown(gt)} and at most {_shown(le)}" if le is not None else (
            f"greater than {_shown(gt)} and below {_shown(lt)}"
        )  # fmt: skip
    wanted = f"a finite number of {unit} {span}"

    def check(value: Any, handler: Any) -> float:
        try:
            if isinstance(value, bool):
                raise ValueError(value)
            return handler(value)
        except (ValidationError, ValueError):
            got = repr(value) if isinstance(value, int | float | str) else type(value).__name__
            raise PydanticCustomError(
                "number_range", "must be {wanted}, got {got}",
                {"wanted": wanted, "got": got[:40]},
            ) from None  # fmt: skip

    constraints = Field(ge=ge, gt=gt, le=le, lt=lt, allow_inf_nan=False, strict=strict, **field)
    return Annotated[float, constraints, WrapValidator(check)]


METRES, SECONDS, SPEED = "metres", "seconds", "metres per second"
MAX_SPEED = 50.0
"""Fastest propulsion, disturbance or push, m/s (ten times any river current)."""
MAX_THRESHOLD_S = 86_400.0
"""Longest target or danger threshold, s (a day; the solve horizon is twice ``shore_s``)."""
Lon = number("degrees of longitude", ge=-180, le=180, strict=True, description="Degrees.")
Lat = number("degrees of latitude", ge=-90, le=90, strict=True, description="Degrees.")
Resolution = number(METRES, ge=0.01, le=10_000, description="Grid cell size, m.")
Padding = number(METRES, ge=0, le=100_000, description="Margin around the reach, m.")
AMax = number(SPEED, gt=0, le=MAX_SPEED, description="Propulsion speed ā, m/s.")
BMax = number(SPEED, ge=0, le=MAX_SPEED, description="Disturbance speed b̄, m/s (below ā).")
APush = number(SPEED, gt=0, le=MAX_SPEED, description="Worst-case push towards the bank, m/s.")
ModelError = number(
    SPEED, ge=0, le=MAX_SPEED,
    description="Bound of |true current − modelled current|, m/s, folded into the solves "
    "(b̄ + model_error < ā).",
)  # fmt: skip
CenterS = number(SECONDS, gt=0, le=MAX_THRESHOLD_S, description="Target region threshold, s.")


def _epoch(value: str) -> str:
    try:
        return format_epoch(parse_epoch(value))
    except (InvalidInput, OverflowError, OSError, ValueError) as error:
        message = (
            str(error) if isinstance(error, InvalidInput) else f"tidal_epoch {value!r}: {error}"
        )
        raise PydanticCustomError("tidal_epoch", message) from None


TidalEpoch = Annotated[
    str,
    Field(
        min_length=1, max_length=40, pattern=NO_CONTROL,
        description="The mission's tidal reference: the ISO-8601 UTC instant of M2 phase 0° "
        "(peak ebb discharge), e.g. 2026-12-01T00:00:00Z; phase advances 360° per 12.42 h "
        "(T_M2). Given back in the Z form. Drifters select tidal_phase policies from it.",
    ),
    AfterValidator(_epoch),
]  # fmt: skip
ShoreS = number(SECONDS, gt=0, le=MAX_THRESHOLD_S, description="Danger region threshold, s.")


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _few_unknown_fields(cls, data: Any) -> Any:
        fields = cls.model_fields
        if isinstance(data, dict) and len(data) > len(fields) + MAX_UNKNOWN_FIELDS:
            unknown = [key for key in data if key not in fields]
            if len(unknown) > MAX_UNKNOWN_FIELDS:
                first = ", ".join(repr(str(key)[:40]) for key in unknown[:3])
                raise PydanticCustomError(
                    "extra_forbidden",
                    "{count} unknown fields (the first: {first}); the fields are {fields}",
                    {"count": f"{len(unknown):,}", "first": first, "fields": ", ".join(fields)},
                )  # fmt: skip
        return data


class _Out(BaseModel):
    model_config = ConfigDict(from_attributes=True)
