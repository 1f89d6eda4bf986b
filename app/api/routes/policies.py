"""Policies: metadata, the v1 file (ETag, 304, Range for flaky GSM links), contours, previews."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Response, status
from fastapi.responses import FileResponse

from app.api.deps import DB, PolicyUrlDep, Reader, StoreDep, Viewer
from app.api.responses import GeoJSONResponse
from app.api.schemas import Contours, PathId, PolicyOut
from app.jobs.task import PREVIEW_LAYERS
from app.services import policies
from app.services.errors import NotFound

router = APIRouter(tags=["policies"])

POLICY_MEDIA_TYPE = "application/vnd.driftnav.policy"
CACHE = "private, max-age=0, must-revalidate"


def _etag_matches(header: str | None, etag: str) -> bool:
    if header is None:
        return False
    if header.strip() == "*":
        return True
    tags = [t.strip().removeprefix("W/") for t in header.split(",")]
    return etag in tags


@router.get("/missions/{mission_id}/policies", response_model=list[PolicyOut])
def list_policies(
    mission_id: PathId, session: DB, policy_url: PolicyUrlDep, _: Viewer
) -> list[PolicyOut]:
    rows = policies.list_policies(session=session, mission_id=mission_id, policy_url=policy_url)
    return [PolicyOut.model_validate(p) for p in rows]


@router.get("/policies/{policy_id}", response_model=PolicyOut)
def get_policy(policy_id: PathId, session: DB, policy_url: PolicyUrlDep, _: Viewer) -> PolicyOut:
    return PolicyOut.model_validate(
        policies.policy_by_id(session=session, policy_id=policy_id, policy_url=policy_url)
    )


@router.get(
    "/policies/{policy_id}/file",
    response_class=Response,
    responses={
        200: {"content": {POLICY_MEDIA_TYPE: {}}, "description": "The v1 policy file."},
        206: {"description": "The requested byte range."},
        304: {"description": "The client's copy (If-None-Match) is current."},
    },
)
def download_policy(
    policy_id: PathId,
    session: DB,
    store: StoreDep,
    who: Reader,
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """The policy file. ``ETag`` is its SHA-256; ``Range: bytes=N-`` resumes a download.
    Operators (viewer and above) may fetch any; a drifter only those of its manifest's mission
    and path choice."""
    policy = policies.policy_for_download(session=session, policy_id=policy_id, drifter=who.drifter)
    etag = f'"{policy.sha256}"'
    headers = {"ETag": etag, "Cache-Control": CACHE}
    if _etag_matches(if_none_match, etag):
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
    path = policies.checked_policy_file(store=store, policy=policy)
    return FileResponse(
        path,
        media_type=POLICY_MEDIA_TYPE,
        headers=headers,
        filename=f"{policy.sha256[:16]}.dnp",
    )


@router.get(
    "/policies/{policy_id}/contours", response_class=GeoJSONResponse, response_model=Contours
)
def get_policy_contours(policy_id: PathId, session: DB, store: StoreDep, _: Viewer) -> Response:
    """GeoJSON of the danger line, the target line and infeasible cells (lon/lat)."""
    _, data = policies.policy_artifact(
        session=session, store=store, policy_id=policy_id, kind="contours", suffix=".geojson"
    )
    return Response(data, media_type="application/geo+json")


@router.get(
    "/policies/{policy_id}/previews/{layer}.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def get_policy_preview(
    policy_id: PathId, layer: str, session: DB, store: StoreDep, _: Viewer
) -> Response:
    """A map overlay of ``v_shore``, ``v_center``, ``heading`` or ``flow``; its lon/lat
    bounds and colour scale are in the policy's ``preview`` metadata."""
    if layer not in PREVIEW_LAYERS:
        raise NotFound(f"no preview layer {layer!r}; layers: {list(PREVIEW_LAYERS)}")
    policy, data = policies.policy_artifact(
        session=session, store=store, policy_id=policy_id, kind="previews",
        suffix=f".{layer}.png",
    )  # fmt: skip
    return Response(data, media_type="image/png", headers={"ETag": f'"{policy.sha256}-{layer}"'})
