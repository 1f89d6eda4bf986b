"""Service settings from ``DRIFTNAV_*`` environment variables (pydantic-settings)."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings"]

MIGRATIONS_DIR = Path(__file__).resolve().parent.parent / "migrations"
FRONTEND_DIR = Path(__file__).resolve().parent.parent / "frontend" / "dist"


class Settings(BaseSettings):
    """Everything configurable, with defaults that run the demo on one laptop."""

    model_config = SettingsConfigDict(env_prefix="DRIFTNAV_", frozen=True)

    data_dir: Path = Field(Path("data"), description="Policy files, uploads, SQLite database.")
    database_url: str = Field("", description="SQLAlchemy URL; empty: SQLite in data_dir.")
    dask_scheduler: str = Field("", description="tcp://host:port; empty: embedded workers.")
    workers: int = Field(1, ge=1, le=64, description="Embedded worker processes.")
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    seed_demo: bool = Field(True, description="Seed the demo mission into an empty database.")
    max_cells: int = Field(4_000_000, ge=100, description="Largest mission grid, cells.")
    max_body_bytes: int = Field(4 * 2**20, ge=1024, description="Largest JSON request body.")
    max_upload_bytes: int = Field(64 * 2**20, ge=1024, description="Largest flow/KML upload.")
    job_max_attempts: int = Field(3, ge=1, le=20, description="Runs before a job is failed.")
    job_lease_s: float = Field(
        30.0, gt=0, description="A running job not renewed for this long is orphaned."
    )
    job_poll_s: float = Field(0.5, gt=0, description="How often the dispatcher looks for work.")
    stale_after_s: float = Field(600.0, gt=0, description="A drifter silent this long is stale.")
    derive_interval_s: float = Field(
        2.0, gt=0, description="How often new fixes are turned into fleet events, s."
    )
    tile_url: str = Field(
        "", description="Map tile URL template for the planner (empty: no base map)."
    )
    flow_max_arrows: int = Field(
        2000, ge=1, le=100_000, description="Most flow-preview arrows one request may ask for."
    )
    sim_max_drifters: int = Field(
        100, ge=1, le=10_000, description="Most drifters in one simulation from the planner."
    )
    sim_max_duration_s: float = Field(
        4 * 3600.0, gt=0, description="Longest simulation from the planner, simulated s."
    )
    rate_device_per_s: float = Field(
        10.0, gt=0, description="Requests per second one drifter may make (per API process)."
    )
    rate_device_burst: int = Field(
        100, ge=1, description="Requests a drifter may make at once before its rate applies."
    )
    rate_operator_per_s: float = Field(
        100.0, gt=0, description="Requests per second one operator token may make (per process)."
    )
    rate_operator_burst: int = Field(
        2000, ge=1, description="Requests an operator token may make at once (a dashboard load)."
    )
    rate_auth_failures_per_s: float = Field(
        0.5, gt=0, description="Failed authentications per second one client address may make."
    )
    rate_auth_failures_burst: int = Field(
        50, ge=1, description="Failed authentications from one address before it gets 429."
    )
    max_queued_jobs: int = Field(
        200, ge=1, description="Most solve jobs accepted or running at once, all missions."
    )
    cors_origins: str = Field(
        "",
        description="Comma-separated origins (https://host:port) allowed to call the API from "
        "a browser; empty: same origin only, no CORS headers.",
    )
    public_url: str = Field(
        "",
        description="The service's public base URL (https://host[:port][/prefix]) for the links "
        "it hands out (policy file URLs); empty: links are paths relative to the server. Never "
        "taken from the request's Host header.",
    )
    trusted_proxies: str = Field(
        "",
        description="Comma-separated addresses or networks of reverse proxies whose "
        "X-Forwarded-For/-Proto is believed (e.g. 127.0.0.1, or * on a network only the proxy "
        "reaches); empty: none, the client address is the connection's.",
    )
    migrations_dir: Path = MIGRATIONS_DIR
    frontend_dir: Path = Field(
        FRONTEND_DIR, description="The built browser app served at / (`make run` builds it)."
    )

    @cached_property
    def cors_origin_list(self) -> list[str]:
        """``cors_origins`` as a list, without blanks or trailing slashes."""
        return [o.strip().rstrip("/") for o in self.cors_origins.split(",") if o.strip()]

    @cached_property
    def trusted_proxy_list(self) -> list[str]:
        """``trusted_proxies`` as a list, without blanks."""
        return [p.strip() for p in self.trusted_proxies.split(",") if p.strip()]

    @cached_property
    def url(self) -> str:
        """The database URL in effect."""
        return self.database_url or f"sqlite:///{(self.data_dir / 'driftnav.sqlite3').resolve()}"
