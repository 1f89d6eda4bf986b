"""Missions and what a planner draws on them: regions, path choices, tidal windows, flow files."""

from __future__ import annotations

import re
import unicodedata
from typing import Annotated, Any

from fastapi import APIRouter, Body, File, Form, Request, Response, UploadFile, status
from sqlalchemy import func, select

from app.api.deps import DB, Planner, Viewer
from app.api.schemas import (
    FlowFileOut,
    MissionIn,
    MissionOut,
    MissionPatch,
    PathChoiceIn,
    PathChoiceOut,
    PathId,
    WindowIn,
    WindowOut,
)
from app.core.errors import UnreadableFlowFile
from app.core.kml import kml_to_geojson
from app.core.spec import FLOW_FORMATS, build_mission, mission_grid
from app.db.models import Drifter, FlowFile, Mission, PathChoice, TidalWindow, utcnow
from app.services.errors import Conflict, NotFound
from app.services.missions import (
    check_mission,
    check_path_choice,
    check_regions,
    check_window,
    flow_file_of,
    get_mission,
    get_window,
    mission_spec,
    region_collection,
    regions_rows,
    storable,
    url_name,
    utm_zone,
    window_spec,
)
from app.store import sha256_hex

router = APIRouter(prefix="/missions", tags=["missions"])


def mission_out(mission: Mission) -> MissionOut:
    *_, grid = mission_grid(mission_spec(mission, with_regions=False))
    return MissionOut.model_validate(
        {
            **{c: getattr(mission, c) for c in MissionOut.model_fields if hasattr(mission, c)},
            "utm_zone": utm_zone(mission.epsg),
            "grid": {
                "epsg": grid.epsg,
                "nx": grid.nx,
                "ny": grid.ny,
                "dx": grid.dx,
                "dy": grid.dy,
                "cells": grid.size,
            },
        }
    )


def _settings(request: Request):
    return request.app.state.settings


def _store(request: Request):
    return request.app.state.store


# -- missions ---------------------------------------------------------------------------


@router.get("", response_model=list[MissionOut])
def list_missions(session: DB, _: Viewer) -> list[MissionOut]:
    missions = session.scalars(select(Mission).order_by(Mission.id)).all()
    return [mission_out(m) for m in missions]


@router.post("", response_model=MissionOut, status_code=status.HTTP_201_CREATED)
def create_mission(request: Request, body: MissionIn, session: DB, _: Planner) -> MissionOut:
    fields = body.model_dump()
    if session.scalar(select(Mission.id).where(Mission.name == body.name)) is not None:
        raise Conflict(f"a mission named {body.name!r} exists already")
    grid = check_mission(fields, _settings(request).max_cells)
    mission = Mission(**fields, epsg=grid.epsg)
    session.add(mission)
    session.commit()
    return mission_out(mission)


@router.get("/{mission_id}", response_model=MissionOut)
def get_mission_by_id(mission_id: PathId, session: DB, _: Viewer) -> MissionOut:
    return mission_out(get_mission(session, mission_id))


@router.patch("/{mission_id}", response_model=MissionOut)
def update_mission(
    request: Request, mission_id: PathId, body: MissionPatch, session: DB, _: Planner
) -> MissionOut:
    mission = get_mission(session, mission_id)
    changes = body.model_dump(exclude_unset=True)
    fields = {**mission_spec(mission, with_regions=False), **changes}
    fields.pop("regions")
    grid = check_mission(fields, _settings(request).max_cells)
    if "water" in changes and mission.regions:  # regions must still overlap the river
        check_regions(fields["water"], mission.path_choices, region_collection(mission))
    for key, value in changes.items():
        setattr(mission, key, value)
    mission.epsg = grid.epsg
    session.commit()
    return mission_out(mission)


@router.delete("/{mission_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_mission(mission_id: PathId, session: DB, _: Planner) -> Response:
    session.delete(get_mission(session, mission_id))
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# -- regions ----------------------------------------------------------------------------


@router.get("/{mission_id}/regions")
def get_regions(mission_id: PathId, session: DB, _: Viewer) -> dict[str, Any]:
    """The regions as a GeoJSON FeatureCollection (labels in ``properties.label``)."""
    return region_collection(get_mission(session, mission_id))


def _replace_regions(session, mission: Mission, collection: dict[str, Any]) -> dict[str, Any]:
    regions = check_regions(mission.water, mission.path_choices, collection)
    mission.regions.clear()
    session.flush()
    mission.regions.extend(regions_rows(regions, collection))
    mission.updated_at = utcnow()
    session.commit()
    return region_collection(mission)


@router.put("/{mission_id}/regions")
def put_regions(
    mission_id: PathId,
    session: DB,
    _: Planner,
    collection: Annotated[dict[str, Any], Body(description="GeoJSON FeatureCollection")],
) -> dict[str, Any]:
    """Replace all regions with a FeatureCollection of labelled Polygon/MultiPolygon."""
    return _replace_regions(session, get_mission(session, mission_id), collection)


@router.post("/{mission_id}/regions/kml")
def import_regions_kml(
    mission_id: PathId, session: DB, _: Planner, file: Annotated[UploadFile, File()]
) -> dict[str, Any]:
    """Replace all regions with the polygon placemarks of a KML or KMZ file (names → labels)."""
    mission = get_mission(session, mission_id)
    collection = kml_to_geojson(file.file.read())
    return _replace_regions(session, mission, collection)


# -- path choices -----------------------------------------------------------------------


def _choice(session, mission_id: int, name: str) -> PathChoice:
    name = url_name(name)
    choice = storable(name) and session.scalar(
        select(PathChoice).where(PathChoice.mission_id == mission_id, PathChoice.name == name)
    )
    if not choice:
        raise NotFound(f"mission {mission_id} has no path choice {name!r}")
    return choice


@router.get("/{mission_id}/path-choices", response_model=list[PathChoiceOut])
def list_path_choices(mission_id: PathId, session: DB, _: Viewer) -> list[PathChoice]:
    return get_mission(session, mission_id).path_choices


@router.post(
    "/{mission_id}/path-choices", response_model=PathChoiceOut, status_code=status.HTTP_201_CREATED
)
def create_path_choice(
    request: Request, mission_id: PathId, body: PathChoiceIn, session: DB, _: Planner
) -> PathChoice:
    mission = get_mission(session, mission_id)
    if any(c.name == body.name for c in mission.path_choices):
        raise Conflict(f"mission {mission.name!r} has a path choice {body.name!r} already")
    check_path_choice(mission, body.model_dump(), _settings(request).max_cells)
    choice = PathChoice(mission_id=mission.id, **body.model_dump())
    session.add(choice)
    session.commit()
    return choice


@router.put("/{mission_id}/path-choices/{name}", response_model=PathChoiceOut)
def update_path_choice(
    request: Request, mission_id: PathId, name: str, body: PathChoiceIn, session: DB, _: Planner
) -> PathChoice:
    mission = get_mission(session, mission_id)
    choice = _choice(session, mission_id, name)
    check_path_choice(mission, body.model_dump(), _settings(request).max_cells)
    choice.name, choice.shore, choice.center = body.name, body.shore, body.center
    session.commit()
    return choice


@router.delete("/{mission_id}/path-choices/{name}", status_code=status.HTTP_204_NO_CONTENT)
def delete_path_choice(mission_id: PathId, name: str, session: DB, _: Planner) -> Response:
    """Refused while drifters are assigned to it (reassign them first)."""
    choice = _choice(session, mission_id, name)
    assigned = session.scalars(select(Drifter.name).where(Drifter.path_choice_id == choice.id))
    names = sorted(assigned)
    if names:
        raise Conflict(f"path choice {name!r} is assigned to drifter(s) {names}; reassign them")
    session.delete(choice)
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# -- flow files -------------------------------------------------------------------------


def _upload_name(filename: str | None) -> str:
    """The name an upload is listed under: the file's own name without any directory part or
    control characters (PostgreSQL text cannot hold NUL), at most 255 characters (the
    column), keeping the end, where the extension is."""
    printable = "".join(c for c in filename or "" if unicodedata.category(c) != "Cc")
    return re.split(r"[/\\]", printable)[-1].strip()[-255:] or "upload"


def _flow_format(name: str, head: bytes, declared: str | None) -> str:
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


@router.get("/{mission_id}/flow-files", response_model=list[FlowFileOut])
def list_flow_files(mission_id: PathId, session: DB, _: Viewer) -> list[FlowFile]:
    get_mission(session, mission_id)
    return session.scalars(
        select(FlowFile).where(FlowFile.mission_id == mission_id).order_by(FlowFile.id)
    ).all()


@router.post(
    "/{mission_id}/flow-files",
    response_model=FlowFileOut,
    status_code=status.HTTP_201_CREATED,
    responses={200: {"description": "These bytes were stored already: the existing row."}},
)
def upload_flow_file(
    request: Request,
    response: Response,
    mission_id: PathId,
    session: DB,
    _: Planner,
    file: Annotated[UploadFile, File(description="CSV points or CF/UGRID NetCDF")],
    format: Annotated[str | None, Form()] = None,
    time: Annotated[str | None, Form(max_length=40)] = None,
) -> FlowFile:
    """Store a current file after reading it onto the mission's water cells (so a file that
    is unreadable or does not cover the river is refused now, and nothing is kept). The same
    bytes uploaded again return the stored row, with 200 instead of 201."""
    mission = get_mission(session, mission_id)
    data = file.file.read()
    name = _upload_name(file.filename)
    kind = _flow_format(name, data[:8], format)
    sha = sha256_hex(data)
    existing = session.scalar(
        select(FlowFile).where(FlowFile.mission_id == mission.id, FlowFile.sha256 == sha)
    )
    if existing is not None:
        response.status_code = status.HTTP_200_OK
        return existing
    store = _store(request)
    spec = {
        "name": "upload",
        "validity": {"kind": "time_of_day", "start": 0.0, "end": 0.0},
        "flow": {"kind": "file", "format": kind, "sha256": sha, "time": time, "filename": name},
    }
    build_mission(
        mission_spec(mission, with_regions=False), [], [spec], flow_files={sha: data},
        max_cells=_settings(request).max_cells,
    )  # fmt: skip
    store.put("flows", data)
    flow_file = FlowFile(
        mission_id=mission.id, filename=name, format=kind, sha256=sha, size=len(data)
    )
    session.add(flow_file)
    session.commit()
    return flow_file


# -- tidal windows ----------------------------------------------------------------------


def window_out(window: TidalWindow) -> WindowOut:
    return WindowOut(
        id=window.id,
        name=window.name,
        validity={"kind": window.validity_kind, "start": window.start, "end": window.end},
        flow=window.flow,
    )


def _apply_window(request, session, mission: Mission, body: WindowIn, window: TidalWindow):
    flow = body.flow.model_dump()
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
    window.name = body.name
    window.validity_kind = body.validity.kind
    window.start, window.end = body.validity.start, body.validity.end
    window.flow = flow
    window.flow_file_id = flow_file.id if flow_file else None
    check_window(
        mission, window_spec(window, flow_file), flow_file, _store(request),
        _settings(request).max_cells,
    )  # fmt: skip


@router.get("/{mission_id}/windows", response_model=list[WindowOut])
def list_windows(mission_id: PathId, session: DB, _: Viewer) -> list[WindowOut]:
    return [window_out(w) for w in get_mission(session, mission_id).windows]


@router.post("/{mission_id}/windows", response_model=WindowOut, status_code=201)
def create_window(
    request: Request, mission_id: PathId, body: WindowIn, session: DB, _: Planner
) -> WindowOut:
    mission = get_mission(session, mission_id)
    taken = session.scalar(
        select(func.count()).where(
            TidalWindow.mission_id == mission.id, TidalWindow.name == body.name
        )
    )
    if taken:
        raise Conflict(f"mission {mission.name!r} has a tidal window {body.name!r} already")
    window = TidalWindow(mission_id=mission.id)
    _apply_window(request, session, mission, body, window)
    session.add(window)
    session.commit()
    return window_out(window)


@router.put("/{mission_id}/windows/{name}", response_model=WindowOut)
def update_window(
    request: Request, mission_id: PathId, name: str, body: WindowIn, session: DB, _: Planner
) -> WindowOut:
    mission = get_mission(session, mission_id)
    window = get_window(session, mission_id, name)
    with session.no_autoflush:
        _apply_window(request, session, mission, body, window)
    session.commit()
    return window_out(window)


@router.delete("/{mission_id}/windows/{name}", status_code=status.HTTP_204_NO_CONTENT)
def delete_window(mission_id: PathId, name: str, session: DB, _: Planner) -> Response:
    session.delete(get_window(session, mission_id, name))
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
