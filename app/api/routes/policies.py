"""Policies: metadata, the v1 file (ETag, 304, Range for flaky GSM links), contours, previews."""

from __future__ import annotations

import hashlib
import logging
from typing import Annotated

from fastapi import APIRouter, Header, Request, Response, status
from fastapi.responses import FileResponse
from sqlalchemy import select

from app.api.deps import DB, Reader, Viewer
from app.api.schemas import PathId, PolicyOut
from app.db.models import PathChoice, Policy, TidalWindow
from app.jobs.task import PREVIEW_LAYERS
from app.services.errors import Forbidden, NotFound
from app.services.missions import get_mission
from app.services.missions import get_policy as policy_row  # get_policy is the route's name
from app.store import CorruptBlob

router = APIRouter(tags=["policies"])

log = logging.getLogger(__name__)

POLICY_MEDIA_TYPE = "application/vnd.driftnav.policy"
CACHE = "private, max-age=0, must-revalidate"


def policy_url(request: Request, policy: Policy) -> str:
    """The policy file's URL: under the configured ``public_url``, else a path relative to the
    server. Never built from the request's Host header, which the client chooses."""
    path = request.app.url_path_for("download_policy", policy_id=policy.id)
    return request.app.state.settings.public_url.rstrip("/") + path


def policy_out(request: Request, session, policy: Policy) -> PolicyOut:
    return PolicyOut.model_validate(
        {
            **{k: getattr(policy, k) for k in PolicyOut.model_fields if hasattr(policy, k)},
            "window": session.get(TidalWindow, policy.window_id).name,
            "path_choice": session.get(PathChoice, policy.path_choice_id).name,
            "url": policy_url(request, policy),
        }
    )


def _etag_matches(header: str | None, etag: str) -> bool:
    if header is None:
        return False
    if header.strip() == "*":
        return True
    tags = [t.strip().removeprefix("W/") for t in header.split(",")]
    return etag in tags


def _artifact(request: Request, policy: Policy, kind: str, suffix: str) -> bytes:
    try:
        return request.app.state.store.get(kind, policy.sha256, suffix)
    except FileNotFoundError:
        raise NotFound(
            f"policy {policy.id}'s {kind} file {suffix[1:]} is missing from the data directory"
        ) from None


@router.get("/missions/{mission_id}/policies", response_model=list[PolicyOut])
def list_policies(request: Request, mission_id: PathId, session: DB, _: Viewer) -> list[PolicyOut]:
    get_mission(session, mission_id)
    policies = session.scalars(
        select(Policy).where(Policy.mission_id == mission_id).order_by(Policy.id)
    )
    return [policy_out(request, session, p) for p in policies]


@router.get("/policies/{policy_id}", response_model=PolicyOut)
def get_policy(request: Request, policy_id: PathId, session: DB, _: Viewer) -> PolicyOut:
    return policy_out(request, session, policy_row(session, policy_id))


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
    request: Request,
    policy_id: PathId,
    session: DB,
    who: Reader,
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """The policy file. ``ETag`` is its SHA-256; ``Range: bytes=N-`` resumes a download.
    Operators (viewer and above) may fetch any; a drifter only those of its manifest's mission
    and path choice."""
    policy = policy_row(session, policy_id)
    if who.drifter is not None and (
        (policy.mission_id, policy.path_choice_id)
        != (who.drifter.mission_id, who.drifter.path_choice_id)
    ):
        raise Forbidden("a drifter may download only its own mission and path choice's policies")
    etag = f'"{policy.sha256}"'
    headers = {"ETag": etag, "Cache-Control": CACHE}
    if _etag_matches(if_none_match, etag):
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
    path = request.app.state.store.path("policies", policy.sha256)
    if not path.is_file():
        raise NotFound(f"policy {policy_id}'s file is missing from the data directory")
    # Checked on every download, ranges too (a 50 kB file hashes in a tenth of a
    # millisecond): a file damaged on disk after an earlier download is not served either.
    with path.open("rb") as f:  # in chunks: a large mission's file is tens of MB
        digest = hashlib.file_digest(f, "sha256").hexdigest()
    if digest != policy.sha256:
        log.error("policy %s: %s does not match its SHA-256", policy_id, path)
        raise CorruptBlob(
            f"policy {policy_id}'s file policies/{policy.sha256} does not match its SHA-256 "
            "(damaged in the data directory); solve its window again to rebuild it"
        )
    return FileResponse(
        path,
        media_type=POLICY_MEDIA_TYPE,
        headers=headers,
        filename=f"{policy.sha256[:16]}.dnp",
    )


@router.get(
    "/policies/{policy_id}/contours",
    response_class=Response,
    responses={200: {"content": {"application/geo+json": {}}}},
)
def get_policy_contours(request: Request, policy_id: PathId, session: DB, _: Viewer) -> Response:
    """GeoJSON of the danger line, the target line and infeasible cells (lon/lat)."""
    policy = policy_row(session, policy_id)
    data = _artifact(request, policy, "contours", ".geojson")
    return Response(data, media_type="application/geo+json")


@router.get(
    "/policies/{policy_id}/previews/{layer}.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def get_policy_preview(
    request: Request, policy_id: PathId, layer: str, session: DB, _: Viewer
) -> Response:
    """A map overlay of ``v_shore``, ``v_center``, ``heading`` or ``flow``; its lon/lat
    bounds and colour scale are in the policy's ``preview`` metadata."""
    if layer not in PREVIEW_LAYERS:
        raise NotFound(f"no preview layer {layer!r}; layers: {list(PREVIEW_LAYERS)}")
    policy = policy_row(session, policy_id)
    data = _artifact(request, policy, "previews", f".{layer}.png")
    return Response(data, media_type="image/png", headers={"ETag": f'"{policy.sha256}-{layer}"'})
