"""Seed the demo fork mission into an empty database and queue its solves."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.core.reach import DEFAULT_METHOD
from app.core.scenarios import DEMO
from app.core.spec import scenario_spec
from app.db.models import Mission, PathChoice, TidalWindow
from app.services.missions import check_mission, check_regions, regions_rows
from app.services.solves import enqueue_solves
from app.store import BlobStore

__all__ = ["seed_demo"]


def seed_demo(session: Session, *, max_cells: int, max_attempts: int, store: BlobStore) -> bool:
    """On first start (no mission at all) add the demo mission, its two path choices and
    tidal windows, and enqueue every solve. Returns whether it seeded. The caller commits."""
    if session.scalar(select(func.count()).select_from(Mission)):
        return False
    spec = scenario_spec(DEMO)
    fields = {k: v for k, v in spec["mission"].items() if k != "regions"}
    grid = check_mission(fields, max_cells)
    mission = Mission(**fields, title=DEMO.title, epsg=grid.epsg)
    regions = check_regions(mission.water, [], spec["mission"]["regions"])
    mission.regions = regions_rows(regions, spec["mission"]["regions"])
    mission.path_choices = [PathChoice(**c) for c in spec["choices"]]
    mission.windows = [
        TidalWindow(
            name=w["name"],
            validity_kind=w["validity"]["kind"],
            start=w["validity"]["start"],
            end=w["validity"]["end"],
            flow=w["flow"],
        )
        for w in spec["windows"]
    ]
    session.add(mission)
    session.flush()
    enqueue_solves(
        session, mission, mission.windows, mission.path_choices, method=DEFAULT_METHOD,
        max_attempts=max_attempts, max_cells=max_cells, store=store,
    )  # fmt: skip
    return True
