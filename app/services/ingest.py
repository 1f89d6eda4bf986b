"""Storing a drifter's decoded fixes through the process's ingest writer, then telling the
event deriver and the live feed."""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session

from app.db.models import Drifter
from app.services.tracks import fix_json

__all__ = ["LIVE_FIXES", "ingest_fixes"]

LIVE_FIXES = 50
"""Newest accepted fixes of one request published to the live map (not a backlog)."""


def ingest_fixes(
    *, session: Session, writer, deriver, publish: Callable[[str, dict[str, Any]], None],
    drifter: Drifter, items: list, protocol: str,
) -> dict[str, Any]:  # fmt: skip
    """Store ``items`` (``app.telemetry`` decodes) for ``drifter`` with ``writer`` (an
    ``app.jobs.ingest.IngestWriter``); the counts and per-item results. The request's
    session is rolled back first: it holds no connection while the writer stores."""
    drifter_id, name = drifter.id, drifter.name
    session.rollback()  # hold no connection while the writer stores the fixes
    result = writer.store(drifter_id, items, protocol=protocol, now=datetime.now(UTC))
    if result.accepted:
        deriver.mark(drifter_id)
        for fix in result.accepted[-LIVE_FIXES:]:
            publish("fix", {"drifter_id": drifter_id, "drifter": name, **fix_json(fix)})
    return {**result.counts(), "results": result.results}
