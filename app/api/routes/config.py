"""What the browser app needs before anyone logs in: the base map and the limits it checks."""

from __future__ import annotations

from fastapi import APIRouter

from app import __version__
from app.api.deps import SettingsDep
from app.api.schemas import ConfigOut

router = APIRouter(tags=["config"])


@router.get("/config", response_model=ConfigOut)
def get_config(settings: SettingsDep) -> ConfigOut:
    """Public, and only settings that are no secret: the tile URL, the version, and the
    limits the planner validates against before it sends a request."""
    return ConfigOut(
        version=__version__,
        tile_url=settings.tile_url,
        stale_after_s=settings.stale_after_s,
        max_cells=settings.max_cells,
        max_body_bytes=settings.max_body_bytes,
        max_upload_bytes=settings.max_upload_bytes,
        max_flow_arrows=settings.flow_max_arrows,
        max_sim_drifters=settings.sim_max_drifters,
        max_sim_duration_s=settings.sim_max_duration_s,
    )
