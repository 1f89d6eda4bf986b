"""Drifters and their manifests, operator tokens, and the public configuration."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    Field,
)

from app.api.schemas.base import (
    MissionName,
    Name,
    RowId,
    _In,
    _Out,
)
from app.api.schemas.missions import Validity


class DrifterIn(_In):
    name: MissionName
    mission_id: RowId
    path_choice: Name


class DrifterPatch(_In):
    mission_id: RowId | None = None
    path_choice: Name | None = None


class DrifterOut(_Out):
    id: int
    name: str
    mission_id: int
    path_choice: str
    created_at: datetime


class DrifterCreated(DrifterOut):
    token: str = Field(description="The drifter's device secret, shown this once.")


class DeviceToken(BaseModel):
    token: str = Field(description="A new device secret (the old one stops working).")


class ManifestEntry(BaseModel):
    window: str
    validity: Validity
    policy_id: int
    sha256: str
    size: int
    url: str
    created_at: datetime
    current: bool = Field(
        description="Built from the mission's current inputs; false: the window, path choice "
        "or mission changed since this policy was solved."
    )
    certified: bool = Field(description="Its feasibility report has a certificate that passed.")
    feasible: bool = Field(description="Its feasibility report passed.")
    overridden: bool = Field(
        description="Served from a publication a planner made despite refused problems (see "
        "the publication's override)."
    )


class TidalReference(BaseModel):
    """How a drifter computes the tidal phase of its UTC clock: ``phase = 360° · frac((t −
    epoch) / period_s)``, to select among ``tidal_phase`` policies."""

    epoch: str = Field(description="ISO-8601 UTC instant of phase 0° (peak ebb discharge).")
    epoch_unix_s: float = Field(description="The epoch as UNIX time, s.")
    period_s: float = Field(description="M2 period, s (12.42 h).")
    constituent: Literal["M2"] = "M2"


class Manifest(BaseModel):
    drifter: str
    mission: str
    path_choice: str
    tidal_reference: TidalReference
    policies: list[ManifestEntry]
    missing: list[str] = Field(description="Windows with no policy yet for this path choice.")
    publication_id: int | None = Field(
        None, description="The publication served; null: the mission was never published."
    )


class TokenIn(_In):
    name: Annotated[str, Field(min_length=1, max_length=64)]
    role: Literal["viewer", "planner", "admin"]


class TokenOut(_Out):
    id: int
    name: str
    role: str
    created_at: datetime
    revoked_at: datetime | None


class TokenCreated(TokenOut):
    """A new token: the only answer that carries its secret."""

    token: str = Field(description="The secret: shown once, only its SHA-256 is kept.")


class ConfigOut(BaseModel):
    """Public settings for the browser app (nothing secret)."""

    version: str = Field(description="driftnav's version.")
    tile_url: str = Field(description="XYZ tile URL template; empty: no base map.")
    stale_after_s: float = Field(description="A drifter silent this long is stale, s.")
    max_cells: int = Field(description="Largest mission grid, cells.")
    max_body_bytes: int = Field(description="Largest JSON request body, bytes.")
    max_upload_bytes: int = Field(description="Largest flow-file or KML upload, bytes.")
    max_flow_arrows: int = Field(description="Most arrows one flow preview may ask for.")
    max_sim_drifters: int = Field(description="Most drifters in one simulation.")
    max_sim_duration_s: float = Field(description="Longest simulation, simulated s.")


# -- the planner's map queries (app/services/planner.py) ----------------------------------
