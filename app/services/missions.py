"""Mission rows ↔ the core's JSON spec, and the checks made before anything is stored.

Every write is validated by building what a solve would build from it (geometry, grid, path
targets, the window's current), so bad input fails at the request that introduced it, with
the core's message, and never half-way through a queued solve.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Sequence
from typing import Any

import shapely
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.errors import InvalidGeometry, UnreadableFlowFile
from app.core.geometry import parse_outline, parse_regions
from app.core.grid import Grid
from app.core.kml import kml_to_geojson
from app.core.spec import FLOW_FORMATS, build_mission, check_name, mission_grid
from app.db.models import (
    Drifter,
    FlowFile,
    Mission,
    PathChoice,
    Policy,
    Region,
    TidalWindow,
    utcnow,
)
from app.services.errors import Conflict, NotFound
from app.store import BlobStore, sha256_hex

__all__ = [
    "MISSION_FIELDS",
    "check_mission",
    "check_path_choice",
    "check_regions",
    "check_window",
    "choice_spec",
    "create_mission",
    "create_path_choice",
    "create_window",
    "delete_mission",
    "delete_path_choice",
    "delete_window",
    "flow_file_of",
    "flow_format",
    "get_mission",
    "get_path_choice",
    "get_policy",
    "get_window",
    "list_flow_files",
    "list_missions",
    "list_path_choices",
    "list_windows",
    "mission_regions",
    "mission_spec",
    "region_collection",
    "regions_rows",
    "replace_regions",
    "storable",
    "update_mission",
    "update_path_choice",
    "update_window",
    "upload_flow_file",
    "upload_name",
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


# -- what the routes call: one function per operation, committing what it changes ----------


def list_missions(*, session: Session) -> list[Mission]:
    return list(session.scalars(select(Mission).order_by(Mission.id)))


def create_mission(*, session: Session, fields: dict[str, Any], max_cells: int) -> Mission:
    """A new mission; Conflict when the name is taken."""
    if session.scalar(select(Mission.id).where(Mission.name == fields["name"])) is not None:
        raise Conflict(f"a mission named {fields['name']!r} exists already")
    grid = check_mission(fields, max_cells)
    mission = Mission(**fields, epsg=grid.epsg)
    session.add(mission)
    session.commit()
    return mission


def update_mission(
    *, session: Session, mission_id: int, changes: dict[str, Any], max_cells: int
) -> Mission:
    """Apply ``changes`` (the fields a PATCH sets) after checking the mission they make."""
    mission = get_mission(session, mission_id)
    fields = {**mission_spec(mission, with_regions=False), **changes}
    fields.pop("regions")
    grid = check_mission(fields, max_cells)
    if "water" in changes and mission.regions:  # regions must still overlap the river
        check_regions(fields["water"], mission.path_choices, region_collection(mission))
    for key, value in changes.items():
        setattr(mission, key, value)
    mission.epsg = grid.epsg
    session.commit()
    return mission


def delete_mission(*, session: Session, mission_id: int) -> None:
    session.delete(get_mission(session, mission_id))
    session.commit()


def mission_regions(*, session: Session, mission_id: int) -> dict[str, Any]:
    return region_collection(get_mission(session, mission_id))


def replace_regions(
    *, session: Session, mission_id: int, collection: dict[str, Any] | None = None,
    kml: bytes | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Replace all regions of a mission with ``collection`` or the polygon placemarks of the
    KML/KMZ file ``kml``; the stored FeatureCollection."""
    mission = get_mission(session, mission_id)
    if kml is not None:
        collection = kml_to_geojson(kml)
    regions = check_regions(mission.water, mission.path_choices, collection)
    mission.regions.clear()
    session.flush()
    mission.regions.extend(regions_rows(regions, collection))
    mission.updated_at = utcnow()
    session.commit()
    return region_collection(mission)


def get_path_choice(session: Session, mission_id: int, name: str) -> PathChoice:
    name = url_name(name)
    choice = storable(name) and session.scalar(
        select(PathChoice).where(PathChoice.mission_id == mission_id, PathChoice.name == name)
    )
    if not choice:
        raise NotFound(f"mission {mission_id} has no path choice {name!r}")
    return choice


def list_path_choices(*, session: Session, mission_id: int) -> list[PathChoice]:
    return get_mission(session, mission_id).path_choices


def create_path_choice(
    *, session: Session, mission_id: int, fields: dict[str, Any], max_cells: int
) -> PathChoice:
    mission = get_mission(session, mission_id)
    if any(c.name == fields["name"] for c in mission.path_choices):
        raise Conflict(f"mission {mission.name!r} has a path choice {fields['name']!r} already")
    check_path_choice(mission, fields, max_cells)
    choice = PathChoice(mission_id=mission.id, **fields)
    session.add(choice)
    session.commit()
    return choice


def update_path_choice(
    *, session: Session, mission_id: int, name: str, fields: dict[str, Any], max_cells: int
) -> PathChoice:
    mission = get_mission(session, mission_id)
    choice = get_path_choice(session, mission_id, name)
    check_path_choice(mission, fields, max_cells)
    choice.name, choice.shore, choice.center = fields["name"], fields["shore"], fields["center"]
    session.commit()
    return choice


def delete_path_choice(*, session: Session, mission_id: int, name: str) -> None:
    """Refused while drifters are assigned to it (reassign them first)."""
    choice = get_path_choice(session, mission_id, name)
    assigned = session.scalars(select(Drifter.name).where(Drifter.path_choice_id == choice.id))
    names = sorted(assigned)
    if names:
        raise Conflict(f"path choice {name!r} is assigned to drifter(s) {names}; reassign them")
    session.delete(choice)
    session.commit()


def list_flow_files(*, session: Session, mission_id: int) -> list[FlowFile]:
    get_mission(session, mission_id)
    return list(
        session.scalars(
            select(FlowFile).where(FlowFile.mission_id == mission_id).order_by(FlowFile.id)
        )
    )


def upload_name(filename: str | None) -> str:
    """The name an upload is listed under: the file's own name without any directory part or
    control characters (PostgreSQL text cannot hold NUL), at most 255 characters (the
    column), keeping the end, where the extension is."""
    printable = "".join(c for c in filename or "" if unicodedata.category(c) != "Cc")
    return re.split(r"[/\\]", printable)[-1].strip()[-255:] or "upload"


def flow_format(name: str, head: bytes, declared: str | None) -> str:
    if declared is not None:
        if declared not in FLOW_FORMATS:
            raise UnreadableFlowFile(f"format must be one of {FLOW_FORMATS}, got {declared!r}")
        return declared
    if head.startswith((b"\x89HDF\r\n\x1a\n", b"CDF")):
        return "netcdf"
    if name.lower().endswith(".csv"):
        return "csv"
    raise UnreadableFlowFile(
        f"{name!r} is neither NetCDF (by its signature) nor a .csv file; pass format=csv|netcdf"
    )


def upload_flow_file(
    *, session: Session, store: BlobStore, mission_id: int, data: bytes,
    filename: str | None, format: str | None, time: str | None, max_cells: int,
) -> tuple[FlowFile, bool]:  # fmt: skip
    """Store a current file after reading it onto the mission's water cells; the row, and
    whether it is new (False: these bytes were stored already, the existing row)."""
    mission = get_mission(session, mission_id)
    name = upload_name(filename)
    kind = flow_format(name, data[:8], format)
    sha = sha256_hex(data)
    existing = session.scalar(
        select(FlowFile).where(FlowFile.mission_id == mission.id, FlowFile.sha256 == sha)
    )
    if existing is not None:
        return existing, False
    spec = {
        "name": "upload",
        "validity": {"kind": "time_of_day", "start": 0.0, "end": 0.0},
        "flow": {"kind": "file", "format": kind, "sha256": sha, "time": time, "filename": name},
    }
    build_mission(
        mission_spec(mission, with_regions=False), [], [spec], flow_files={sha: data},
        max_cells=max_cells,
    )  # fmt: skip
    store.put("flows", data)
    flow_file = FlowFile(
        mission_id=mission.id, filename=name, format=kind, sha256=sha, size=len(data)
    )
    session.add(flow_file)
    session.commit()
    return flow_file, True


def _apply_window(
    session: Session, store: BlobStore, mission: Mission, window: TidalWindow,
    fields: dict[str, Any], max_cells: int,
) -> None:  # fmt: skip
    flow = fields["flow"]
    if flow["kind"] == "synthetic":
        flow["banks"] = [{"position": list(b["position"]), "fraction": b["fraction"]}
                         for b in flow["banks"]]  # fmt: skip
        if flow["depth_model"] is None:  # uniform depth: stored (and hashed) as before the key
            del flow["depth_model"]
        elif flow["depth_model"]["kind"] == "points":
            flow["depth_model"]["points"] = [
                {"position": list(p["position"]), "depth": p["depth"]}
                for p in flow["depth_model"]["points"]
            ]
    flow_file = flow_file_of(session, mission, flow)
    validity = fields["validity"]
    window.name = fields["name"]
    window.validity_kind = validity["kind"]
    window.start, window.end = validity["start"], validity["end"]
    window.flow = flow
    window.flow_file_id = flow_file.id if flow_file else None
    check_window(mission, window_spec(window, flow_file), flow_file, store, max_cells)


def list_windows(*, session: Session, mission_id: int) -> list[TidalWindow]:
    return get_mission(session, mission_id).windows


def create_window(
    *, session: Session, store: BlobStore, mission_id: int, fields: dict[str, Any],
    max_cells: int,
) -> TidalWindow:  # fmt: skip
    """A new tidal window from a WindowIn's fields; Conflict when the name is taken."""
    mission = get_mission(session, mission_id)
    taken = session.scalar(
        select(func.count()).where(
            TidalWindow.mission_id == mission.id, TidalWindow.name == fields["name"]
        )
    )
    if taken:
        raise Conflict(f"mission {mission.name!r} has a tidal window {fields['name']!r} already")
    window = TidalWindow(mission_id=mission.id)
    _apply_window(session, store, mission, window, fields, max_cells)
    session.add(window)
    session.commit()
    return window


def update_window(
    *, session: Session, store: BlobStore, mission_id: int, name: str,
    fields: dict[str, Any], max_cells: int,
) -> TidalWindow:  # fmt: skip
    mission = get_mission(session, mission_id)
    window = get_window(session, mission_id, name)
    with session.no_autoflush:
        _apply_window(session, store, mission, window, fields, max_cells)
    session.commit()
    return window


def delete_window(*, session: Session, mission_id: int, name: str) -> None:
    session.delete(get_window(session, mission_id, name))
    session.commit()
