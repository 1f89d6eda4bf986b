"""Response bodies of the telemetry routes (a drifter's fixes, segments and drift velocities,
the fleet's events and summary) and of the GeoJSON a mission's regions and a policy's
contours are answered as. Times are ISO 8601 strings with their offset, as stored."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.api.schemas.planner import PointGeometry

__all__ = [
    "ContourFeature",
    "ContourProperties",
    "Contours",
    "DriftVelocities",
    "DriftVelocity",
    "DriftVelocityProperties",
    "EventOut",
    "FixOut",
    "FleetDrifter",
    "Mode",
    "RegionFeature",
    "RegionProperties",
    "Regions",
    "SegmentOut",
]

Mode = Literal["drift", "actuate"]
ISO_TIME = "ISO 8601 with its UTC offset."


class FixOut(BaseModel):
    """A stored fix."""

    t: str = Field(description=ISO_TIME)
    lat: float = Field(description="Degrees.")
    lon: float = Field(description="Degrees.")
    mode: Mode = Field(description="The controller's mode at the fix.")
    seq: int | None = Field(description="The drifter's sequence number, if it sent one.")
    policy_sha: str | None = Field(description="SHA-256 (prefix) of the policy it ran.")
    battery_v: float | None = Field(description="Battery voltage, V.")
    hdop: float | None
    sats: int | None


class SegmentOut(BaseModel):
    """A run of consecutive fixes in one controller mode."""

    mode: Mode
    start: str = Field(description=ISO_TIME)
    end: str = Field(description=ISO_TIME)
    fixes: int


class EventOut(BaseModel):
    """A fleet event (``app.jobs.deriver``): stale, beaching risk, branch reached, …"""

    id: int
    drifter_id: int
    kind: str
    t: str = Field(description=ISO_TIME)
    detail: dict[str, Any] = Field(description="What the event's kind records (JSON values).")
    acknowledged_at: str | None = Field(description=f"{ISO_TIME} Null: still open.")
    acknowledged_by: str | None = Field(description="The acknowledging token's name.")


class FleetDrifter(BaseModel):
    """One drifter of the fleet summary: its last fix and track, and its open alerts."""

    drifter_id: int
    name: str
    mission_id: int
    path_choice: str
    fixes: int = Field(description="Fixes stored.")
    last_fix: FixOut | None
    mode: Mode | None
    battery_v: float | None
    branch_reached: str | None = Field(
        description="The path choice whose own branch holds its latest fix in one."
    )
    actuated_fraction: float = Field(description="Share of its tracked time actuated.")
    alerts: dict[str, int] = Field(description="Open (unacknowledged) events by kind.")


# -- GeoJSON ------------------------------------------------------------------------------


class RegionProperties(BaseModel):
    """A region's properties as drawn or imported, with its ``label``."""

    model_config = ConfigDict(extra="allow")

    label: str


class RegionFeature(BaseModel):
    type: Literal["Feature"]
    properties: RegionProperties
    geometry: dict[str, Any] = Field(description="A GeoJSON Polygon or MultiPolygon, lon/lat.")


class Regions(BaseModel):
    """A mission's regions, in the order they were given."""

    type: Literal["FeatureCollection"]
    features: list[RegionFeature]


class ContourProperties(BaseModel):
    role: Literal["danger", "target", "infeasible", "cut_off"] = Field(
        description="danger: V_shore = shore_s; target: V_center = center_s; infeasible: the "
        "failing cells; cut_off: cells cut off from the target."
    )
    level: float | None = Field(
        None, description="The contour's level, s (the lines only; absent on the areas)."
    )


class ContourGeometry(BaseModel):
    type: Literal["MultiLineString", "MultiPolygon"]
    coordinates: list[Any] = Field(description="Lon/lat, WGS84.")


class ContourFeature(BaseModel):
    type: Literal["Feature"]
    geometry: ContourGeometry
    properties: ContourProperties


class Contours(BaseModel):
    """A policy's danger and target lines and its failing cells."""

    type: Literal["FeatureCollection"]
    features: list[ContourFeature]


class DriftVelocityProperties(BaseModel):
    time: str = Field(description="ISO 8601 UTC.")
    u: float = Field(description="m/s along the UTM grid's x axis.")
    v: float = Field(description="m/s along the UTM grid's y axis.")
    u_true: float = Field(description="m/s towards true east.")
    v_true: float = Field(description="m/s towards true north.")
    segment: int = Field(description="The drift segment it was estimated in.")
    fix_index: int


class DriftVelocity(BaseModel):
    type: Literal["Feature"]
    geometry: PointGeometry
    properties: DriftVelocityProperties


class DriftVelocities(BaseModel):
    """Drift-only current estimates (RFC 7946)."""

    type: Literal["FeatureCollection"]
    utm_epsg: int = Field(description="The UTM zone of the u, v axes.")
    features: list[DriftVelocity]
