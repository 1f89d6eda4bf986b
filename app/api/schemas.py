"""Request and response bodies of /api/v1 (SI units; GeoJSON in WGS84 lon/lat)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import Path, Query
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationError,
    WrapValidator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from app.core.errors import InvalidInput
from app.core.flow.tide import EPOCH_ZERO, format_epoch, parse_epoch
from app.core.reach import DEFAULT_METHOD
from app.core.spec import MAX_DEPTH_POINTS, check_path_name

__all__ = [
    "BankPoint",
    "ChannelDepthModel",
    "CheckedEntryOut",
    "ConfigOut",
    "DepthPoint",
    "DepthPointsModel",
    "DeviceToken",
    "DrifterCreated",
    "DrifterIn",
    "DrifterOut",
    "DrifterPatch",
    "FeasibilityOut",
    "FileFlow",
    "FlowArrows",
    "FlowFileOut",
    "JobOut",
    "Manifest",
    "ManifestEntry",
    "MissionIn",
    "MissionOut",
    "MissionPatch",
    "OverrideIn",
    "OverrideOut",
    "PathChoiceIn",
    "PathChoiceOut",
    "PathId",
    "PolicyOut",
    "PolicySample",
    "Problem",
    "PublicationCheckOut",
    "PublicationOut",
    "PublishIn",
    "PublishProblemOut",
    "QueryId",
    "RowId",
    "SimulationIn",
    "SimulationOut",
    "SolveRequest",
    "SolveResponse",
    "SyntheticFlow",
    "TidalReference",
    "TokenCreated",
    "TokenIn",
    "TokenOut",
    "ValidationProblem",
    "Validity",
    "WindowIn",
    "WindowOut",
]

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


class MissionIn(_In):
    name: MissionName
    title: Title = ""
    resolution_m: Resolution
    padding_m: Padding = 0.0
    a_max: AMax
    b_max: BMax
    a_push: APush
    model_error: ModelError = 0.0
    tidal_epoch: TidalEpoch = EPOCH_ZERO
    center_s: CenterS = 8.0
    shore_s: ShoreS = 300.0
    water: GeoJSON = Field(description="River outline: GeoJSON Polygon/Feature(Collection).")
    reach: GeoJSON | None = Field(
        None, description="Modelled rectangle (open ends); default the water's bounding box."
    )


class MissionPatch(_In):
    title: Title | None = None
    resolution_m: Resolution | None = None
    padding_m: Padding | None = None
    a_max: AMax | None = None
    b_max: BMax | None = None
    a_push: APush | None = None
    model_error: ModelError | None = None
    tidal_epoch: TidalEpoch | None = None
    center_s: CenterS | None = None
    shore_s: ShoreS | None = None
    water: GeoJSON | None = None
    reach: GeoJSON | None = None


class GridOut(BaseModel):
    epsg: int
    nx: int
    ny: int
    dx: float
    dy: float
    cells: int


class MissionOut(_Out):
    id: int
    name: str
    title: str
    resolution_m: float
    padding_m: float
    a_max: float
    b_max: float
    a_push: float
    model_error: float
    tidal_epoch: str = Field(description="ISO-8601 UTC instant of tidal phase 0° (peak ebb).")
    center_s: float
    shore_s: float
    epsg: int
    utm_zone: str
    grid: GridOut
    water: GeoJSON
    reach: GeoJSON | None
    created_at: datetime
    updated_at: datetime


class PathChoiceIn(_In):
    name: Name
    shore: list[Annotated[str, Field(min_length=1, max_length=64)]] = Field(max_length=MAX_NAMES)
    center: list[Annotated[str, Field(min_length=1, max_length=64)]] = Field(
        min_length=1, max_length=MAX_NAMES
    )


class PathChoiceOut(_Out):
    id: int
    name: str
    shore: list[str]
    center: list[str]


CycleValue = number("seconds of day (or degrees of tidal phase)", ge=0, lt=86_400)


class Validity(_In):
    kind: Literal["time_of_day", "tidal_phase"]
    start: CycleValue = Field(description="UTC seconds of day, or degrees of tidal phase.")
    end: CycleValue


class BankPoint(_In):
    position: tuple[Lon, Lat] = Field(description="[lon, lat] on the land piece.")
    fraction: number(
        "(a fraction)", ge=0, le=1, description="Stream-function fraction of that bank."
    )


DISCHARGE, MAX_DISCHARGE = "cubic metres per second", 1e6  # the Amazon carries 2·10⁵ m³/s
Discharge = number(DISCHARGE, ge=-MAX_DISCHARGE, le=MAX_DISCHARGE)


class ChannelDepthModel(_In):
    """Channel depth model (``app.core.flow.ChannelDepth``): a parabolic cross-section from
    ``bank_depth`` at the banks to the flow's ``depth`` at the thalweg, which moves toward the
    outer bank of bends by ``bend_shift`` times width over radius of curvature."""

    kind: Literal["channel"]
    bank_depth: number(
        METRES, gt=0, le=11_000,
        description="Depth at the banks, m (at most the flow's depth, the thalweg's).",
    )  # fmt: skip
    bend_shift: number(
        "(dimensionless)", ge=0, le=10,
        description="Thalweg shift toward the outer bank per unit width/radius (0: symmetric).",
    ) = 1.0  # fmt: skip


class DepthPoint(_In):
    position: tuple[Lon, Lat] = Field(description="[lon, lat] inside the modelled reach.")
    depth: number(METRES, gt=0, le=11_000, description="Measured water depth, m.")


class DepthPointsModel(_In):
    """Depth interpolated from measured points (``app.core.flow.depth_from_points``: inverse
    distance squared over the nearest 8); the flow's ``depth`` is then not used."""

    kind: Literal["points"]
    points: list[DepthPoint] = Field(min_length=1, max_length=MAX_DEPTH_POINTS)


class SyntheticFlow(_In):
    kind: Literal["synthetic"]
    discharge: Discharge = Field(description="Mean river discharge, m³/s.")
    tidal_amplitude: number(
        DISCHARGE, ge=0, le=MAX_DISCHARGE, description="M2 discharge amplitude, m³/s."
    ) = 0.0
    phase: number(
        "degrees", ge=0, lt=360,
        description="M2 phase the current is solved for, degrees in [0, 360): 0 peak ebb "
        "(mean + amplitude), 180 peak flood (mean − amplitude).",
    ) = 0.0  # fmt: skip
    depth: number(
        METRES, gt=0, le=11_000,
        description="Uniform depth, m; with a channel depth_model, the thalweg's.",
    )  # fmt: skip
    banks: list[BankPoint] = Field(min_length=1, max_length=64)
    depth_model: (
        Annotated[ChannelDepthModel | DepthPointsModel, Field(discriminator="kind")] | None
    ) = Field(None, description="Depth varying across the channel; omitted or null: uniform.")


class FileFlow(_In):
    kind: Literal["file"]
    flow_file_id: RowId
    time: str | None = Field(None, max_length=40, description="ISO time to select, NetCDF.")


class WindowIn(_In):
    name: Name
    validity: Validity
    flow: Annotated[SyntheticFlow | FileFlow, Field(discriminator="kind")]


class WindowOut(_Out):
    id: int
    name: str
    validity: Validity
    flow: dict[str, Any]


class FlowFileOut(_Out):
    id: int
    filename: str
    format: str
    sha256: str
    size: int
    created_at: datetime


class SolveRequest(_In):
    windows: list[Name] | None = Field(
        None, max_length=MAX_NAMES, description="Tidal windows; default all."
    )
    path_choices: list[Name] | None = Field(
        None, max_length=MAX_NAMES, description="Path choices; default all."
    )
    method: Literal["levelset", "fast"] = Field(
        DEFAULT_METHOD,
        description="MTTR solver: levelset (default, certified before repair) or fast (previews).",
    )


class JobOut(_Out):
    id: int
    mission_id: int
    window: str
    path_choice: str
    method: str
    inputs_hash: str
    status: str
    progress: int
    attempts: int
    max_attempts: int
    reused: bool
    error: str | None
    worker: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    timings: dict[str, Any] | None
    policy_id: int | None


class SolveResponse(BaseModel):
    jobs: list[JobOut]


class PolicyOut(_Out):
    id: int
    mission_id: int
    window: str
    path_choice: str
    sha256: str
    size: int
    method: str
    inputs_hash: str
    feasibility: dict[str, Any]
    timings: dict[str, Any]
    preview: dict[str, Any]
    created_at: datetime
    url: str


class DrifterIn(_In):
    name: MissionName
    mission_id: RowId
    path_choice: Name


class DrifterPatch(_In):
    mission_id: RowId | None = None
    path_choice: Name | None = None


class DrifterOut(_Out):
    id: int
    name: str
    mission_id: int
    path_choice: str
    created_at: datetime


class DrifterCreated(DrifterOut):
    token: str = Field(description="The drifter's device secret, shown this once.")


class DeviceToken(BaseModel):
    token: str = Field(description="A new device secret (the old one stops working).")


class ManifestEntry(BaseModel):
    window: str
    validity: Validity
    policy_id: int
    sha256: str
    size: int
    url: str
    created_at: datetime
    current: bool = Field(
        description="Built from the mission's current inputs; false: the window, path choice "
        "or mission changed since this policy was solved."
    )
    certified: bool = Field(description="Its feasibility report has a certificate that passed.")
    feasible: bool = Field(description="Its feasibility report passed.")
    overridden: bool = Field(
        description="Served from a publication a planner made despite refused problems (see "
        "the publication's override)."
    )


class TidalReference(BaseModel):
    """How a drifter computes the tidal phase of its UTC clock: ``phase = 360° · frac((t −
    epoch) / period_s)``, to select among ``tidal_phase`` policies."""

    epoch: str = Field(description="ISO-8601 UTC instant of phase 0° (peak ebb discharge).")
    epoch_unix_s: float = Field(description="The epoch as UNIX time, s.")
    period_s: float = Field(description="M2 period, s (12.42 h).")
    constituent: Literal["M2"] = "M2"


class Manifest(BaseModel):
    drifter: str
    mission: str
    path_choice: str
    tidal_reference: TidalReference
    policies: list[ManifestEntry]
    missing: list[str] = Field(description="Windows with no policy yet for this path choice.")
    publication_id: int | None = Field(
        None, description="The publication served; null: the mission was never published."
    )


class TokenIn(_In):
    name: Annotated[str, Field(min_length=1, max_length=64)]
    role: Literal["viewer", "planner", "admin"]


class TokenOut(_Out):
    id: int
    name: str
    role: str
    created_at: datetime
    revoked_at: datetime | None


class TokenCreated(TokenOut):
    """A new token: the only answer that carries its secret."""

    token: str = Field(description="The secret: shown once, only its SHA-256 is kept.")


class ConfigOut(BaseModel):
    """Public settings for the browser app (nothing secret)."""

    version: str = Field(description="driftnav's version.")
    tile_url: str = Field(description="XYZ tile URL template; empty: no base map.")
    stale_after_s: float = Field(description="A drifter silent this long is stale, s.")
    max_cells: int = Field(description="Largest mission grid, cells.")
    max_body_bytes: int = Field(description="Largest JSON request body, bytes.")
    max_upload_bytes: int = Field(description="Largest flow-file or KML upload, bytes.")
    max_flow_arrows: int = Field(description="Most arrows one flow preview may ask for.")
    max_sim_drifters: int = Field(description="Most drifters in one simulation.")
    max_sim_duration_s: float = Field(description="Longest simulation, simulated s.")


# -- the planner's map queries (app/services/planner.py) ----------------------------------

Seconds = Annotated[float | None, Field(description="Seconds; null: infinite.")]


class PointGeometry(BaseModel):
    type: Literal["Point"]
    coordinates: tuple[float, float] = Field(description="[lon, lat], WGS84.")


class LineGeometry(BaseModel):
    type: Literal["LineString"]
    coordinates: list[tuple[float, float]] = Field(description="[[lon, lat], ...], WGS84.")


class FlowArrowProperties(BaseModel):
    u: float = Field(description="Current towards true east, m/s.")
    v: float = Field(description="Current towards true north, m/s.")
    speed: float = Field(description="m/s.")
    bearing_deg: float | None = Field(
        description="Where the water goes, degrees clockwise from true north; null if still."
    )


class FlowArrow(BaseModel):
    type: Literal["Feature"]
    geometry: PointGeometry
    properties: FlowArrowProperties


class FlowArrows(BaseModel):
    """A window's current at water cells of a regular subgrid of the mission grid."""

    type: Literal["FeatureCollection"]
    window: str
    t: float = Field(description="Seconds into the window, as asked.")
    steady: bool = Field(description="The current does not change within the window.")
    stride: int = Field(description="Grid cells between arrows.")
    spacing_m: float = Field(description="Metres between arrows.")
    features: list[FlowArrow]


class PolicySample(BaseModel):
    """The hover readout: the nearest cell's values and the controller's test at the point."""

    policy_id: int
    lon: float
    lat: float
    inside_grid: bool
    cell: tuple[int, int] | None = Field(description="[row, col] of the nearest cell.")
    v_shore_s: Seconds = Field(description="Time until the current can beach it, s.")
    v_center_s: Seconds = Field(description="Time to reach the centre target, s.")
    heading_deg: float | None = Field(
        description="Optimal heading, compass degrees (true north); null where none."
    )
    in_danger: bool = Field(description="The on-board controller would switch the motors on.")
    in_target: bool = Field(description="Inside L: the controller would switch them off.")


class FailingCellProperties(BaseModel):
    row: int
    col: int
    v_shore_s: Seconds
    v_center_s: Seconds
    deficit_s: Seconds = Field(description="V_center − center_s − V_shore, s; null: ∞.")


class FailingCell(BaseModel):
    type: Literal["Feature"]
    geometry: PointGeometry
    properties: FailingCellProperties


class FailingCells(BaseModel):
    type: Literal["FeatureCollection"]
    features: list[FailingCell]


class FeasibilityOut(BaseModel):
    policy_id: int
    summary: dict[str, Any] = Field(description="The feasibility report (counts, worst deficit).")
    truncated: bool = Field(description="More cells fail than are listed.")
    cells: FailingCells


Count = Annotated[int, Field(strict=True, ge=0, le=10_000)]
MAX_SIM_DURATION_S = 7 * 86_400.0
"""Longest simulated time any request may ask for (a week); the service's
``sim_max_duration_s`` setting lowers it (4 h by default)."""
SimDuration = number(
    SECONDS, gt=0, le=MAX_SIM_DURATION_S,
    description="Simulated time, s (default 7200, at most the service's limit).",
)  # fmt: skip


class SimulationIn(_In):
    window: Name
    launch: tuple[tuple[Lon, Lat], tuple[Lon, Lat]] = Field(
        description="Launch line [[lon, lat], [lon, lat]] across open water."
    )
    counts: dict[Name, Count] = Field(
        min_length=1, max_length=100, description="Drifters per path choice."
    )
    seed: int = Field(0, strict=True, ge=0, le=2**31 - 1)
    duration_s: SimDuration | None = None
    disturbance: Literal["constant", "gusty", "worst"] = "constant"
    controlled: bool = Field(
        True, strict=True, description="False: motors never on (passive drift)."
    )
    compare_passive: bool = Field(False, strict=True, description="Also run the passive baseline.")
    # Stress options (app.core.simulate): the simulated world need not be the design one.
    wind_speed_m_s: float | None = Field(
        None, strict=True, ge=0, le=5, allow_inf_nan=False,
        description="Magnitude of the simulated disturbance, m/s, for every model (default: "
        "the mission's design b̄).",
    )  # fmt: skip
    current_error: float = Field(
        0.0, strict=True, ge=0, le=1, allow_inf_nan=False,
        description="F: the simulated current is (1 ± F)·w plus a seeded divergence-free "
        "perturbation of relative RMS F that does not cross the banks.",
    )  # fmt: skip
    gps_sigma_m: float = Field(
        2.0, strict=True, ge=0, le=1000, allow_inf_nan=False,
        description="GPS error per axis, m.",
    )  # fmt: skip
    control_period_s: float = Field(
        2.0, strict=True, ge=0.5, le=600, allow_inf_nan=False,
        description="Seconds between fixes and controller runs.",
    )  # fmt: skip
    actuator_response_s: float = Field(
        0.0, strict=True, ge=0, le=3600, allow_inf_nan=False,
        description="First-order response time of heading and thrust, s (0: at once).",
    )  # fmt: skip
    robustness_margin: bool = Field(
        False, strict=True,
        description="Also bisect the worst-case wind speed for the robustness margin (about 8 "
        "more rollouts).",
    )  # fmt: skip
    through_tide: bool = Field(
        False, strict=True,
        description="The current follows the tidal discharge through the run (unit flow × "
        "Q(t)) and each drifter switches among every window's policy when its window's "
        "tidal-phase range ends; the run starts 600 s before the window's range ends. Every "
        "window needs a synthetic flow and a policy for each path choice with drifters.",
    )  # fmt: skip


class ServedPolicy(BaseModel):
    path_choice: str
    window: str | None = Field(None, description="Its tidal window (through the tide).")
    policy_id: int
    sha256: str
    current: bool = Field(description="Built from the mission's current inputs.")


class SimulatedDrifter(BaseModel):
    drifter: int = Field(description="Launch index along the line.")
    path_choice: str
    outcome: Literal["reached", "beached", "exited", "timeout"]
    branch: str | None = Field(description="The last branch lane it was in.")
    exit_time_s: float | None
    motors_off_fraction: float
    segments: int


class TrackProperties(BaseModel):
    drifter: int
    path_choice: str
    mode: Literal["drift", "actuate"]


class TrackSegment(BaseModel):
    type: Literal["Feature"]
    geometry: LineGeometry
    properties: TrackProperties


class Tracks(BaseModel):
    type: Literal["FeatureCollection"]
    features: list[TrackSegment]


class SimulationOut(BaseModel):
    mission_id: int
    window: str
    seed: int
    duration_s: float
    disturbance: str
    controlled: bool
    policies: list[ServedPolicy]
    drifters: list[SimulatedDrifter]
    trajectories: Tracks
    metrics: dict[str, Any]
    passive_metrics: dict[str, Any] | None
    wind_speed_m_s: float = Field(description="The simulated disturbance's magnitude, m/s.")
    design_b_max_m_s: float = Field(description="The mission's design b̄, m/s.")
    current_error: float
    gps_sigma_m: float
    control_period_s: float
    actuator_response_s: float
    robustness_margin_m_s: float | None = Field(
        description="Largest worst-case wind speed at which no simulated drifter beaches with "
        "these settings and seeds (bisection to robustness.tolerance_m_s); null unless asked."
    )
    robustness: dict[str, Any] | None = Field(
        description="The bisection: margin_m_s, beached_above_m_s, tolerance_m_s, upper_m_s, "
        "capped, beached_without_wind, rollouts, probes."
    )
    through_tide: dict[str, Any] | None = Field(
        None,
        description="Through the tide: start_utc, start_phase_deg, tidal_epoch, windows, "
        "switches (count), switch_times_s, switched ([before, after] window pairs); null "
        "otherwise.",
    )


class PublicationEntryOut(BaseModel):
    window: str
    path_choice: str
    policy_id: int
    sha256: str
    current: bool = Field(description="Built from the mission's inputs when it was published.")


ProblemKind = Literal["missing", "outdated", "uncertified", "failing", "uncovered"]


class PublishProblemOut(BaseModel):
    """One reason a publication is refused: a (window, path choice) without a policy
    (``missing``: no override publishes it), whose policy is ``outdated``, ``uncertified`` or
    ``failing``, or a part of the validity cycle no window covers (``uncovered``)."""

    kind: ProblemKind
    message: str = Field(description="What is wrong, in words.")
    window: str | None = None
    path_choice: str | None = None
    policy_id: int | None = None


class OverrideOut(BaseModel):
    reason: str
    by: str = Field(description="Name of the token that published despite the problems.")
    at: datetime
    problems: list[PublishProblemOut] = Field(description="What was refused and overridden.")


class PublicationOut(BaseModel):
    """A frozen policy set: what drifter manifests serve from its creation until the next."""

    id: int
    mission_id: int
    created_at: datetime
    created_by: str = Field(description="Name of the token that published it.")
    entries: list[PublicationEntryOut]
    override: OverrideOut | None = Field(
        description="Published despite refused problems, and why; null: nothing was refused."
    )


Reason = Annotated[
    str,
    StringConstraints(strip_whitespace=True, min_length=1, max_length=500, pattern=NO_CONTROL),
]


class OverrideIn(_In):
    reason: Reason = Field(description="Why the set goes out despite the problems (recorded).")


class PublishIn(_In):
    override: OverrideIn | None = Field(
        None,
        description="Publish even with outdated, uncertified or failing policies or uncovered "
        "parts of the cycle; recorded on the publication. Without it such a set is refused.",
    )


class CheckedEntryOut(BaseModel):
    window: str
    path_choice: str
    current_inputs: list[str] = Field(
        description="The inputs hash a solve of this pair would have now, one per method: a "
        "job or policy of the pair with another hash is outdated."
    )
    policy_id: int | None = Field(description="The policy a publication would freeze now.")
    sha256: str | None
    current: bool | None = Field(description="That policy is built from the current inputs.")
    certified: bool | None = Field(
        description="Its feasibility report has a certificate that passed."
    )
    feasible: bool | None = Field(description="Its feasibility report passed.")


class PublicationCheckOut(BaseModel):
    """What ``POST …/publish`` would freeze now, and every reason it would refuse to."""

    mission_id: int
    ready: bool = Field(description="Nothing is refused: publishing needs no override.")
    blocked: bool = Field(
        description="No window or path choice, or a pair without a policy: no override helps."
    )
    refusal: str | None = Field(description="The 409 a publish without an override answers.")
    entries: list[CheckedEntryOut]
    uncovered: list[Validity] = Field(description="Parts of the cycle no window covers.")
    problems: list[PublishProblemOut]


class Problem(BaseModel):
    """Every error: one sentence saying what is wrong and what to change."""

    detail: str


class ValidationProblem(Problem):
    """A 422 from request validation also lists each problem (field location, message, type);
    a 422 from a domain check has ``detail`` only."""

    errors: list[dict[str, Any]] | None = None
