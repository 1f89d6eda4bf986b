"""The fleet summary every operator's dashboard polls: per drifter, its path choice, open
alerts and track summary, kept per process and extended by the fixes that arrived since."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.fixes import Fix
from app.core.track import ActuatedTime, fix_key
from app.db.models import FleetEvent, Mission, PathChoice
from app.services.derivation import branch_regions, inputs_digest
from app.services.errors import NotFound
from app.services.policyfiles import LRU
from app.services.tracks import DRIFTER_COLUMNS, drifter_fixes, fix_json, tails_from

__all__ = ["NO_TRACK", "fleet_summary"]


@dataclass(frozen=True)
class _Track:
    """A drifter's track summary (count, last fix, mode, battery, branch reached: the path
    choice whose own branch holds its latest fix there, time actuated) and what extends it."""

    count: int
    time: ActuatedTime
    reached: str | None

    def extended(self, later: Sequence[Fix], branches: dict[str, Any]) -> _Track:
        """With the fixes after ``time.last`` counted."""
        return _Track(
            self.count + len(later),
            self.time.extended(later),
            _branch_reached(later, branches) or self.reached,
        )

    def summary(self) -> dict[str, Any]:
        last = self.time.last
        return {
            "fixes": self.count,
            "last_fix": fix_json(last),
            "mode": last.mode,
            "battery_v": last.battery_v,
            "branch_reached": self.reached,
            "actuated_fraction": self.time.fraction,
        }


NO_TRACK = {
    "fixes": 0,
    "last_fix": None,
    "mode": None,
    "battery_v": None,
    "branch_reached": None,
    "actuated_fraction": 0.0,
}


def _branch_reached(fixes: Sequence[Fix], branches: dict[str, Any]) -> str | None:
    """The path choice whose own branch holds the latest of ``fixes`` that is in one (the
    first such choice in the mission's order where branches overlap; boundary included)."""
    if not fixes:
        return None
    lon = np.array([f.lon for f in fixes])
    lat = np.array([f.lat for f in fixes])
    latest, reached = -1, None
    for name, area in branches.items():
        if area is None:
            continue
        inside = np.flatnonzero(shapely.intersects_xy(area, lon, lat))
        if inside.size and inside[-1] > latest:
            latest, reached = int(inside[-1]), name
    return reached


def _whole_track(session: Session, drifter_id: int, branches: dict[str, Any]) -> _Track | None:
    """The drifter's track summary from all its fixes; None for a drifter without fixes."""
    fixes = drifter_fixes(session, drifter_id)
    if not fixes:
        return None
    time = ActuatedTime.at(fixes[0]).extended(fixes[1:])
    return _Track(len(fixes), time, _branch_reached(fixes, branches))


def fleet_summary(session: Session, mission_id: int | None, cache: LRU) -> list[dict[str, Any]]:
    """Per drifter: path choice, open alerts and its track summary (:class:`_Track`).

    ``cache`` keeps each drifter's track summary under the branch areas' digest: fixes are
    only ever inserted, so the summary holds while the drifter's ``fixes_stored`` is its
    count, and is otherwise extended by the fixes after its last one (read whole when a fix
    arrived before that). Every operator's dashboard polls this; a poll reads only the fixes
    that arrived since the last (reading every fix of the fleet made 20 dashboards saturate
    the API under 1,000 drifters). One cache per database: drifter ids mean nothing across
    databases; ``created_at`` tells a drifter from a deleted one whose id SQLite reuses.
    """
    query = select(
        DRIFTER_COLUMNS.id, DRIFTER_COLUMNS.name, DRIFTER_COLUMNS.mission_id, DRIFTER_COLUMNS.path_choice_id,
        DRIFTER_COLUMNS.created_at, DRIFTER_COLUMNS.fixes_stored,
    ).order_by(DRIFTER_COLUMNS.id)  # fmt: skip
    if mission_id is not None:
        if session.get(Mission, mission_id) is None:
            raise NotFound(f"no mission with id {mission_id}")
        query = query.where(DRIFTER_COLUMNS.mission_id == mission_id)
    drifters = session.execute(query).all()
    ids = [d.id for d in drifters]
    alerts: dict[int, dict[str, int]] = {}
    for drifter_id, kind, count in session.execute(
        select(FleetEvent.drifter_id, FleetEvent.kind, func.count())
        .where(FleetEvent.drifter_id.in_(ids), FleetEvent.acknowledged_at.is_(None))
        .group_by(FleetEvent.drifter_id, FleetEvent.kind)
    ):
        alerts.setdefault(drifter_id, {})[kind] = count
    choices = dict(
        session.execute(
            select(PathChoice.id, PathChoice.name).where(
                PathChoice.id.in_({d.path_choice_id for d in drifters})
            )
        ).all()
    )
    branches: dict[int, tuple[dict[str, Any], bytes]] = {}  # mission -> areas, their digest
    for mission in {d.mission_id for d in drifters}:
        areas = branch_regions(session.get(Mission, mission))[0]
        branches[mission] = (areas, inputs_digest({}, areas))
    keys = {d.id: (d.id, d.created_at, branches[d.mission_id][1]) for d in drifters}
    tracks = {d.id: cache.find(keys[d.id]) for d in drifters}
    # The drifters that reported since: the summaries known are extended by the fixes after
    # their last (all such tails read at once), the others read whole.
    changed = [d for d in drifters if tracks[d.id] is None or tracks[d.id].count != d.fixes_stored]
    cursors = {
        d.id: (fix_key(tracks[d.id].time.last), tracks[d.id].count - 1)
        for d in changed
        if tracks[d.id] is not None
    }
    tails = tails_from(session, cursors)
    for drifter in changed:
        areas = branches[drifter.mission_id][0]
        tail = tails.get(drifter.id)
        if tail is not None:  # tail[0] is the last fix known
            tracks[drifter.id] = tracks[drifter.id].extended(tail[1:], areas)
        else:
            tracks[drifter.id] = _whole_track(session, drifter.id, areas)
        if tracks[drifter.id] is not None:
            cache.put(keys[drifter.id], tracks[drifter.id])
    out = []
    for drifter in drifters:
        known = tracks[drifter.id]
        track = NO_TRACK if known is None else known.summary()
        out.append(
            {
                "drifter_id": drifter.id,
                "name": drifter.name,
                "mission_id": drifter.mission_id,
                "path_choice": choices[drifter.path_choice_id],
                **track,
                "alerts": dict(sorted(alerts.get(drifter.id, {}).items())),
            }
        )
    return out
