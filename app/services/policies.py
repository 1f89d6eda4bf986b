"""Stored policies: their metadata, the files a route serves, and who may download them."""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy import inspect, select
from sqlalchemy.orm import Session

from app.db.models import Drifter, PathChoice, Policy, TidalWindow
from app.services.errors import Forbidden, NotFound
from app.services.missions import get_mission, get_policy
from app.store import BlobStore, CorruptBlob

__all__ = [
    "PolicyUrl",
    "checked_policy_file",
    "list_policies",
    "policy_artifact",
    "policy_by_id",
    "policy_for_download",
    "policy_record",
]

log = logging.getLogger(__name__)

PolicyUrl = Callable[[int], str]
"""The URL of a policy's file from its id (the API edge knows its routes)."""


def policy_record(session: Session, policy: Policy, policy_url: PolicyUrl) -> dict[str, Any]:
    """A policy's columns with its window's and path choice's names and its file's URL."""
    record = {attr.key: getattr(policy, attr.key) for attr in inspect(Policy).column_attrs}
    record["window"] = session.get(TidalWindow, policy.window_id).name
    record["path_choice"] = session.get(PathChoice, policy.path_choice_id).name
    record["url"] = policy_url(policy.id)
    return record


def list_policies(
    *, session: Session, mission_id: int, policy_url: PolicyUrl
) -> list[dict[str, Any]]:
    get_mission(session, mission_id)
    policies = session.scalars(
        select(Policy).where(Policy.mission_id == mission_id).order_by(Policy.id)
    )
    return [policy_record(session, p, policy_url) for p in policies]


def policy_by_id(*, session: Session, policy_id: int, policy_url: PolicyUrl) -> dict[str, Any]:
    return policy_record(session, get_policy(session, policy_id), policy_url)


def policy_for_download(*, session: Session, policy_id: int, drifter: Drifter | None) -> Policy:
    """The policy, when the caller may download it: an operator (``drifter`` None) any, a
    drifter only those of its mission and path choice."""
    policy = get_policy(session, policy_id)
    if drifter is not None and (
        (policy.mission_id, policy.path_choice_id) != (drifter.mission_id, drifter.path_choice_id)
    ):
        raise Forbidden("a drifter may download only its own mission and path choice's policies")
    return policy


def checked_policy_file(*, store: BlobStore, policy: Policy) -> Path:
    """The policy's file in the store, checked against its SHA-256 (on every download, ranges
    too: a 50 kB file hashes in a tenth of a millisecond, and a file damaged on disk after an
    earlier download is not served either)."""
    path = store.path("policies", policy.sha256)
    if not path.is_file():
        raise NotFound(f"policy {policy.id}'s file is missing from the data directory")
    with path.open("rb") as f:  # in chunks: a large mission's file is tens of MB
        digest = hashlib.file_digest(f, "sha256").hexdigest()
    if digest != policy.sha256:
        log.error("policy %s: %s does not match its SHA-256", policy.id, path)
        raise CorruptBlob(
            f"policy {policy.id}'s file policies/{policy.sha256} does not match its SHA-256 "
            "(damaged in the data directory); solve its window again to rebuild it"
        )
    return path


def policy_artifact(
    *, session: Session, store: BlobStore, policy_id: int, kind: str, suffix: str
) -> tuple[Policy, bytes]:
    """A policy and one of its stored artifacts (contours, a preview layer)."""
    policy = get_policy(session, policy_id)
    try:
        return policy, store.get(kind, policy.sha256, suffix)
    except FileNotFoundError:
        raise NotFound(
            f"policy {policy.id}'s {kind} file {suffix[1:]} is missing from the data directory"
        ) from None
