"""The planner's map: flow arrows, a policy's hover readout and failing cells, fleet
simulations."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    Field,
)

from app.api.schemas.base import (
    SECONDS,
    Lat,
    Lon,
    Name,
    _In,
    number,
)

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
