"""Enqueue solves: one job per (tidal window × path choice), reusing unchanged results."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.spec import inputs_hash
from app.db.models import FlowFile, Job, Mission, PathChoice, Policy, TidalWindow, utcnow
from app.service.errors import NotFound
from app.service.missions import choice_spec, mission_spec, window_spec
from app.store import BlobStore, CorruptBlob

__all__ = ["enqueue_solves", "pick"]

ACTIVE = ("accepted", "running")


def pick(items: Sequence, names: Sequence[str] | None, what: str) -> list:
    """The rows named (all when ``names`` is None), or a NotFound naming the unknown ones."""
    if names is None:
        return list(items)
    by_name = {item.name: item for item in items}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise NotFound(f"unknown {what} {unknown}; known: {sorted(by_name)}")
    return [by_name[n] for n in dict.fromkeys(names)]


def enqueue_solves(
    session: Session,
    mission: Mission,
    windows: Sequence[TidalWindow],
    choices: Sequence[PathChoice],
    *,
    method: str,
    max_attempts: int,
    max_cells: int,
    store: BlobStore,
) -> list[Job]:
    """Jobs for every (window, choice): an active job with the same inputs is returned as is;
    a stored policy with the same inputs (and its file present) gives a ``reused`` job that
    is already successful; otherwise a new ``accepted`` job. The caller commits."""
    mission_part = mission_spec(mission)
    flow_files = {
        f.id: f for f in session.scalars(select(FlowFile).where(FlowFile.mission_id == mission.id))
    }
    jobs = []
    for window in windows:
        window_part = window_spec(window, flow_files.get(window.flow_file_id))
        for choice in choices:
            choice_part = choice_spec(choice)
            digest = inputs_hash(mission_part, choice_part, window_part, method)
            active = session.scalar(
                select(Job).where(
                    Job.inputs_hash == digest,
                    Job.window_id == window.id,
                    Job.path_choice_id == choice.id,
                    Job.status.in_(ACTIVE),
                )
            )
            if active is not None:
                jobs.append(active)
                continue
            job = Job(
                mission_id=mission.id,
                window_id=window.id,
                path_choice_id=choice.id,
                method=method,
                inputs_hash=digest,
                spec={
                    "mission": mission_part,
                    "choice": choice_part,
                    "window": window_part,
                    "method": method,
                    "max_cells": max_cells,
                },
                max_attempts=max_attempts,
                created_at=utcnow(),
            )
            stored = _stored_policy(session, digest, window, choice, store)
            if stored is not None:
                job.status, job.progress, job.reused = "successful", 100, True
                job.policy_id, job.finished_at = stored.id, job.created_at
                job.timings = stored.timings
            session.add(job)
            jobs.append(job)
    session.flush()
    return jobs


def _stored_policy(
    session: Session, digest: str, window: TidalWindow, choice: PathChoice, store: BlobStore
) -> Policy | None:
    """The newest policy built from these inputs whose file is present and intact: a
    damaged file must be rebuilt, not handed out again as a fresh result."""
    policies = session.scalars(
        select(Policy)
        .where(
            Policy.inputs_hash == digest,
            Policy.window_id == window.id,
            Policy.path_choice_id == choice.id,
        )
        .order_by(Policy.id.desc())
    )
    for policy in policies:
        try:
            store.get("policies", policy.sha256)
        except (FileNotFoundError, CorruptBlob):
            continue
        return policy
    return None
