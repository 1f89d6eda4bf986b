"""Mission rows ↔ the core's JSON spec, and the checks made before anything is stored.

Every write is validated by building what a solve would build from it (geometry, grid, path
targets, the window's current), so bad input fails at the request that introduced it, with
the core's message, and never half-way through a queued solve.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Sequence
from typing import Any

import shapely
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import InvalidGeometry
from app.core.geometry import parse_outline, parse_regions
from app.core.grid import Grid
from app.core.spec import build_mission, check_name, mission_grid
from app.db.models import FlowFile, Mission, PathChoice, Policy, Region, TidalWindow
from app.services.errors import Conflict, NotFound
from app.store import BlobStore

__all__ = [
    "MISSION_FIELDS",
    "check_mission",
    "check_path_choice",
    "check_regions",
    "check_window",
    "choice_spec",
    "flow_file_of",
    "get_mission",
    "get_policy",
    "get_window",
    "mission_spec",
    "region_collection",
    "regions_rows",
    "storable",
    "url_name",
    "utm_zone",
    "window_spec",
]

MISSION_FIELDS = (
    "name", "resolution_m", "padding_m", "a_max", "b_max", "a_push", "model_error", "center_s",
    "shore_s", "water", "reach", "tidal_epoch",
)  # fmt: skip


def utm_zone(epsg: int) -> str:
    zone, hemisphere = epsg % 100, "N" if epsg // 100 == 326 else "S"
    return f"{zone}{hemisphere}"


def storable(name: str) -> bool:
    """Whether a name from a URL can be looked up at all: PostgreSQL text cannot hold NUL, so
    a name with one is unknown (a 404) rather than a database error."""
    return "\x00" not in name


def url_name(name: str) -> str:
    """A name from a URL path as names are stored: in Unicode NFC (``check_path_name``)."""
    return unicodedata.normalize("NFC", name)


def get_mission(session: Session, mission_id: int) -> Mission:
    mission = session.get(Mission, mission_id)
    if mission is None:
        raise NotFound(f"no mission with id {mission_id}")
    return mission


def get_window(session: Session, mission_id: int, name: str) -> TidalWindow:
    name = url_name(name)
    window = storable(name) and session.scalar(
        select(TidalWindow).where(TidalWindow.mission_id == mission_id, TidalWindow.name == name)
    )
    if not window:
        raise NotFound(f"mission {mission_id} has no tidal window {name!r}")
    return window


def get_policy(session: Session, policy_id: int) -> Policy:
    policy = session.get(Policy, policy_id)
    if policy is None:
        raise NotFound(f"no policy with id {policy_id}")
    return policy


def region_collection(mission: Mission) -> dict[str, Any]:
    """The mission's regions as the FeatureCollection they were drawn as."""
    return {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": r.properties, "geometry": r.geometry}
            for r in mission.regions
        ],
    }


def mission_spec(mission: Mission, *, with_regions: bool = True) -> dict[str, Any]:
    spec = {key: getattr(mission, key) for key in MISSION_FIELDS}
    spec["regions"] = region_collection(mission) if with_regions else None
    return spec


def check_mission(fields: dict[str, Any], max_cells: int) -> Grid:
    """The grid of a mission's fields; raises the core's errors (speeds, outline, cell limit)."""
    _, _, grid = mission_grid({**fields, "regions": None}, max_cells=max_cells)
    return grid


def check_regions(
    water_outline: dict[str, Any], choices: Sequence[PathChoice], collection: dict[str, Any]
) -> dict[str, Any]:
    """Validate a FeatureCollection of regions for a mission's water outline and choices.

    Beyond the GeoJSON checks, a region must overlap the water outline (a polygon drawn
    wholly outside the river is a mistake), and no path choice may lose a region it uses.
    """
    regions = parse_regions(collection)
    water = parse_outline(water_outline)
    for label, geom in regions.items():
        if not shapely.intersects(geom, water):
            raise InvalidGeometry(
                f"region {label!r} lies entirely outside the water outline; draw it over the river"
            )
    for choice in choices:
        missing = sorted(set(choice.shore + choice.center) - set(regions))
        if missing:
            raise Conflict(
                f"path choice {choice.name!r} uses region(s) {missing}, which this upload "
                "drops; change or delete that path choice first"
            )
    return regions


def choice_spec(choice: PathChoice) -> dict[str, Any]:
    return {"name": choice.name, "shore": list(choice.shore), "center": list(choice.center)}


def check_path_choice(mission: Mission, spec: dict[str, Any], max_cells: int) -> None:
    """Names known regions and non-empty targets, or raises the core's error."""
    build_mission(mission_spec(mission), [spec], [], max_cells=max_cells)


def window_spec(window: TidalWindow, flow_file: FlowFile | None) -> dict[str, Any]:
    flow = dict(window.flow)
    if flow["kind"] == "file":
        assert flow_file is not None and flow_file.id == window.flow_file_id
        flow = {
            "kind": "file",
            "format": flow_file.format,
            "sha256": flow_file.sha256,
            "time": flow.get("time"),
            "filename": flow_file.filename,
        }
    return {
        "name": window.name,
        "validity": {"kind": window.validity_kind, "start": window.start, "end": window.end},
        "flow": flow,
    }


def flow_file_of(session: Session, mission: Mission, flow: dict[str, Any]) -> FlowFile | None:
    if flow["kind"] != "file":
        return None
    flow_file = session.scalar(
        select(FlowFile).where(
            FlowFile.id == flow["flow_file_id"], FlowFile.mission_id == mission.id
        )
    )
    if flow_file is None:
        raise NotFound(f"mission {mission.name!r} has no flow file {flow['flow_file_id']}")
    return flow_file


def check_window(
    mission: Mission,
    spec: dict[str, Any],
    flow_file: FlowFile | None,
    store: BlobStore,
    max_cells: int,
) -> None:
    """Builds the window's current on the mission grid, so bank points outside the reach, a
    file that does not cover the water or an unknown NetCDF time fail now."""
    check_name(spec["name"], "window")
    files = {flow_file.sha256: store.get("flows", flow_file.sha256)} if flow_file else {}
    build_mission(mission_spec(mission, with_regions=False), [], [spec], flow_files=files,
                  max_cells=max_cells)  # fmt: skip


def regions_rows(regions_in: dict[str, Any], collection: dict[str, Any]) -> list[Region]:
    """Rows for validated regions, in document order, keeping each feature's properties."""
    rows = []
    features = (
        collection["features"] if collection.get("type") == "FeatureCollection" else [collection]
    )
    for position, (label, feature) in enumerate(zip(regions_in, features, strict=True)):
        properties = dict(feature.get("properties") or {})
        properties["label"] = label
        rows.append(
            Region(label=label, position=position, properties=properties,
                   geometry=feature["geometry"])
        )  # fmt: skip
    return rows
