"""Missions, path choices, tidal windows, flow files, solves, jobs and policies."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    Field,
)

from app.api.schemas.base import (
    MAX_NAMES,
    METRES,
    AMax,
    APush,
    BMax,
    CenterS,
    GeoJSON,
    Lat,
    Lon,
    MissionName,
    ModelError,
    Name,
    Padding,
    Resolution,
    RowId,
    ShoreS,
    TidalEpoch,
    Title,
    _In,
    _Out,
    number,
)
from app.core.flow.tide import EPOCH_ZERO
from app.core.reach import DEFAULT_METHOD
from app.core.spec import MAX_DEPTH_POINTS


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
