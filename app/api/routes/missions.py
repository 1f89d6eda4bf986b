"""Missions and what a planner draws on them: regions, path choices, tidal windows, flow files."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, File, Form, Response, UploadFile, status

from app.api.deps import DB, Planner, SettingsDep, StoreDep, Viewer
from app.api.schemas import (
    FlowFileOut,
    MissionIn,
    MissionOut,
    MissionPatch,
    PathChoiceIn,
    PathChoiceOut,
    PathId,
    Regions,
    WindowIn,
    WindowOut,
)
from app.core.spec import mission_grid
from app.services import missions
from app.services.missions import mission_spec, utm_zone

router = APIRouter(prefix="/missions", tags=["missions"])


def mission_out(mission) -> MissionOut:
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


# -- missions ---------------------------------------------------------------------------


@router.get("", response_model=list[MissionOut])
def list_missions(session: DB, _: Viewer) -> list[MissionOut]:
    return [mission_out(m) for m in missions.list_missions(session=session)]


@router.post("", response_model=MissionOut, status_code=status.HTTP_201_CREATED)
def create_mission(body: MissionIn, session: DB, settings: SettingsDep, _: Planner) -> MissionOut:
    mission = missions.create_mission(
        session=session, fields=body.model_dump(), max_cells=settings.max_cells
    )
    return mission_out(mission)


@router.get("/{mission_id}", response_model=MissionOut)
def get_mission_by_id(mission_id: PathId, session: DB, _: Viewer) -> MissionOut:
    return mission_out(missions.get_mission(session, mission_id))


@router.patch("/{mission_id}", response_model=MissionOut)
def update_mission(
    mission_id: PathId, body: MissionPatch, session: DB, settings: SettingsDep, _: Planner
) -> MissionOut:
    mission = missions.update_mission(
        session=session, mission_id=mission_id, changes=body.model_dump(exclude_unset=True),
        max_cells=settings.max_cells,
    )  # fmt: skip
    return mission_out(mission)


@router.delete("/{mission_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_mission(mission_id: PathId, session: DB, _: Planner) -> Response:
    missions.delete_mission(session=session, mission_id=mission_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# -- regions ----------------------------------------------------------------------------


@router.get("/{mission_id}/regions", response_model=Regions)
def get_regions(mission_id: PathId, session: DB, _: Viewer) -> dict[str, Any]:
    """The regions as a GeoJSON FeatureCollection (labels in ``properties.label``)."""
    return missions.mission_regions(session=session, mission_id=mission_id)


@router.put("/{mission_id}/regions", response_model=Regions)
def put_regions(
    mission_id: PathId,
    session: DB,
    _: Planner,
    collection: Annotated[dict[str, Any], Body(description="GeoJSON FeatureCollection")],
) -> dict[str, Any]:
    """Replace all regions with a FeatureCollection of labelled Polygon/MultiPolygon."""
    return missions.replace_regions(session=session, mission_id=mission_id, collection=collection)


@router.post("/{mission_id}/regions/kml", response_model=Regions)
def import_regions_kml(
    mission_id: PathId, session: DB, _: Planner, file: Annotated[UploadFile, File()]
) -> dict[str, Any]:
    """Replace all regions with the polygon placemarks of a KML or KMZ file (names → labels)."""
    return missions.replace_regions(session=session, mission_id=mission_id, kml=file.file.read())


# -- path choices -----------------------------------------------------------------------


@router.get("/{mission_id}/path-choices", response_model=list[PathChoiceOut])
def list_path_choices(mission_id: PathId, session: DB, _: Viewer) -> list[PathChoiceOut]:
    choices = missions.list_path_choices(session=session, mission_id=mission_id)
    return [PathChoiceOut.model_validate(c) for c in choices]


@router.post(
    "/{mission_id}/path-choices", response_model=PathChoiceOut, status_code=status.HTTP_201_CREATED
)
def create_path_choice(
    mission_id: PathId, body: PathChoiceIn, session: DB, settings: SettingsDep, _: Planner
) -> PathChoiceOut:
    choice = missions.create_path_choice(
        session=session, mission_id=mission_id, fields=body.model_dump(),
        max_cells=settings.max_cells,
    )  # fmt: skip
    return PathChoiceOut.model_validate(choice)


@router.put("/{mission_id}/path-choices/{name}", response_model=PathChoiceOut)
def update_path_choice(
    mission_id: PathId,
    name: str,
    body: PathChoiceIn,
    session: DB,
    settings: SettingsDep,
    _: Planner,
) -> PathChoiceOut:
    choice = missions.update_path_choice(
        session=session, mission_id=mission_id, name=name, fields=body.model_dump(),
        max_cells=settings.max_cells,
    )  # fmt: skip
    return PathChoiceOut.model_validate(choice)


@router.delete("/{mission_id}/path-choices/{name}", status_code=status.HTTP_204_NO_CONTENT)
def delete_path_choice(mission_id: PathId, name: str, session: DB, _: Planner) -> Response:
    """Refused while drifters are assigned to it (reassign them first)."""
    missions.delete_path_choice(session=session, mission_id=mission_id, name=name)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


# -- flow files -------------------------------------------------------------------------


@router.get("/{mission_id}/flow-files", response_model=list[FlowFileOut])
def list_flow_files(mission_id: PathId, session: DB, _: Viewer) -> list[FlowFileOut]:
    rows = missions.list_flow_files(session=session, mission_id=mission_id)
    return [FlowFileOut.model_validate(f) for f in rows]


@router.post(
    "/{mission_id}/flow-files",
    response_model=FlowFileOut,
    status_code=status.HTTP_201_CREATED,
    responses={200: {"description": "These bytes were stored already: the existing row."}},
)
def upload_flow_file(
    response: Response,
    mission_id: PathId,
    session: DB,
    settings: SettingsDep,
    store: StoreDep,
    _: Planner,
    file: Annotated[UploadFile, File(description="CSV points or CF/UGRID NetCDF")],
    format: Annotated[str | None, Form()] = None,
    time: Annotated[str | None, Form(max_length=40)] = None,
) -> FlowFileOut:
    """Store a current file after reading it onto the mission's water cells (so a file that
    is unreadable or does not cover the river is refused now, and nothing is kept). The same
    bytes uploaded again return the stored row, with 200 instead of 201."""
    flow_file, created = missions.upload_flow_file(
        session=session, store=store, mission_id=mission_id, data=file.file.read(),
        filename=file.filename, format=format, time=time, max_cells=settings.max_cells,
    )  # fmt: skip
    if not created:
        response.status_code = status.HTTP_200_OK
    return FlowFileOut.model_validate(flow_file)


# -- tidal windows ----------------------------------------------------------------------


def window_out(window) -> WindowOut:
    return WindowOut(
        id=window.id,
        name=window.name,
        validity={"kind": window.validity_kind, "start": window.start, "end": window.end},
        flow=window.flow,
    )


@router.get("/{mission_id}/windows", response_model=list[WindowOut])
def list_windows(mission_id: PathId, session: DB, _: Viewer) -> list[WindowOut]:
    return [window_out(w) for w in missions.list_windows(session=session, mission_id=mission_id)]


@router.post("/{mission_id}/windows", response_model=WindowOut, status_code=201)
def create_window(
    mission_id: PathId,
    body: WindowIn,
    session: DB,
    settings: SettingsDep,
    store: StoreDep,
    _: Planner,
) -> WindowOut:
    window = missions.create_window(
        session=session, store=store, mission_id=mission_id, fields=body.model_dump(),
        max_cells=settings.max_cells,
    )  # fmt: skip
    return window_out(window)


@router.put("/{mission_id}/windows/{name}", response_model=WindowOut)
def update_window(
    mission_id: PathId,
    name: str,
    body: WindowIn,
    session: DB,
    settings: SettingsDep,
    store: StoreDep,
    _: Planner,
) -> WindowOut:
    window = missions.update_window(
        session=session, store=store, mission_id=mission_id, name=name,
        fields=body.model_dump(), max_cells=settings.max_cells,
    )  # fmt: skip
    return window_out(window)


@router.delete("/{mission_id}/windows/{name}", status_code=status.HTTP_204_NO_CONTENT)
def delete_window(mission_id: PathId, name: str, session: DB, _: Planner) -> Response:
    missions.delete_window(session=session, mission_id=mission_id, name=name)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
