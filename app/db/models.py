"""Database rows: the durable truth of missions, solve jobs, policies, drifters and tokens.

Geometry is stored as GeoJSON (lon/lat) in JSON columns: the planner draws it and the core
parses it, and no spatial query needs PostGIS. Every schema change is an Alembic migration in
``migrations/versions``; ``tests/web/test_migrations.py`` checks they match these models.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from app.jobs.states import JobStatus, JobTransitions

__all__ = [
    "ROLES",
    "ApiToken",
    "Base",
    "Drifter",
    "FleetEvent",
    "FlowFile",
    "Job",
    "Mission",
    "PathChoice",
    "Policy",
    "Publication",
    "PublicationEntry",
    "Region",
    "TelemetryFix",
    "TidalWindow",
    "UTCDateTime",
    "utcnow",
]

ROLES = ("viewer", "planner", "admin")
"""Operator roles, each allowed what the previous one is plus more."""

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator):
    """Timezone-aware UTC datetimes on every engine (SQLite keeps no offset)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is not None and value.utcoffset() is None:
            raise ValueError("naive datetime stored; use timezone-aware UTC")
        return None if value is None else value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.utcoffset() is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {  # noqa: RUF012 (SQLAlchemy reads it as a class attribute)
        dict[str, Any]: JSON,
        list[Any]: JSON,
        datetime: UTCDateTime,
    }


class ApiToken(Base):
    """An operator's bearer token; only its SHA-256 is kept."""

    __tablename__ = "api_tokens"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    role: Mapped[str] = mapped_column(String(16))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None]


class Mission(Base):
    __tablename__ = "missions"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    title: Mapped[str] = mapped_column(String(200), default="")
    resolution_m: Mapped[float] = mapped_column(Float)
    padding_m: Mapped[float] = mapped_column(Float, default=0.0)
    a_max: Mapped[float] = mapped_column(Float)
    b_max: Mapped[float] = mapped_column(Float)
    a_push: Mapped[float] = mapped_column(Float)
    model_error: Mapped[float] = mapped_column(Float, default=0.0)
    tidal_epoch: Mapped[str] = mapped_column(String(40), default="1970-01-01T00:00:00Z")
    center_s: Mapped[float] = mapped_column(Float, default=8.0)
    shore_s: Mapped[float] = mapped_column(Float, default=300.0)
    epsg: Mapped[int] = mapped_column(Integer)
    water: Mapped[dict[str, Any]]
    reach: Mapped[dict[str, Any] | None]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    regions: Mapped[list[Region]] = relationship(
        back_populates="mission", cascade="all, delete-orphan", order_by="Region.position"
    )
    path_choices: Mapped[list[PathChoice]] = relationship(
        back_populates="mission", cascade="all, delete-orphan", order_by="PathChoice.id"
    )
    windows: Mapped[list[TidalWindow]] = relationship(
        back_populates="mission", cascade="all, delete-orphan", order_by="TidalWindow.id"
    )


class Region(Base):
    __tablename__ = "regions"
    __table_args__ = (UniqueConstraint("mission_id", "label"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    label: Mapped[str] = mapped_column(String(64))
    position: Mapped[int] = mapped_column(Integer)
    properties: Mapped[dict[str, Any]]
    geometry: Mapped[dict[str, Any]]
    mission: Mapped[Mission] = relationship(back_populates="regions")


class PathChoice(Base):
    __tablename__ = "path_choices"
    __table_args__ = (UniqueConstraint("mission_id", "name"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(32))
    shore: Mapped[list[Any]]
    center: Mapped[list[Any]]
    mission: Mapped[Mission] = relationship(back_populates="path_choices")


class FlowFile(Base):
    """An uploaded current (CSV or NetCDF), stored content-addressed in the data directory."""

    __tablename__ = "flow_files"
    __table_args__ = (UniqueConstraint("mission_id", "sha256"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    filename: Mapped[str] = mapped_column(String(255))
    format: Mapped[str] = mapped_column(String(16))
    sha256: Mapped[str] = mapped_column(String(64))
    size: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class TidalWindow(Base):
    __tablename__ = "tidal_windows"
    __table_args__ = (UniqueConstraint("mission_id", "name"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(32))
    validity_kind: Mapped[str] = mapped_column(String(16))
    start: Mapped[float] = mapped_column(Float)
    end: Mapped[float] = mapped_column(Float)
    flow: Mapped[dict[str, Any]]
    flow_file_id: Mapped[int | None] = mapped_column(
        ForeignKey("flow_files.id", ondelete="RESTRICT")
    )
    mission: Mapped[Mission] = relationship(back_populates="windows")


class Policy(Base):
    """A built policy file (content-addressed by its SHA-256) and what the planner shows."""

    __tablename__ = "policies"
    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    window_id: Mapped[int] = mapped_column(ForeignKey("tidal_windows.id", ondelete="CASCADE"))
    path_choice_id: Mapped[int] = mapped_column(ForeignKey("path_choices.id", ondelete="CASCADE"))
    inputs_hash: Mapped[str] = mapped_column(String(64), index=True)
    sha256: Mapped[str] = mapped_column(String(64), index=True)
    size: Mapped[int] = mapped_column(Integer)
    method: Mapped[str] = mapped_column(String(16))
    feasibility: Mapped[dict[str, Any]]
    timings: Mapped[dict[str, Any]]
    preview: Mapped[dict[str, Any]]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Job(JobTransitions, Base):
    """One solve (tidal window × path choice). The row is the queue: workers claim it by a
    conditional update, renew a lease while running, and a lapsed lease means orphaned. Its
    states and the moves between them are in ``app.jobs.states``."""

    __tablename__ = "jobs"
    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    window_id: Mapped[int] = mapped_column(ForeignKey("tidal_windows.id", ondelete="CASCADE"))
    path_choice_id: Mapped[int] = mapped_column(ForeignKey("path_choices.id", ondelete="CASCADE"))
    method: Mapped[str] = mapped_column(String(16))
    inputs_hash: Mapped[str] = mapped_column(String(64), index=True)
    spec: Mapped[dict[str, Any]]
    status: Mapped[str] = mapped_column(String(16), index=True, default=JobStatus.ACCEPTED)
    progress: Mapped[int] = mapped_column(Integer, default=0)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    reused: Mapped[bool] = mapped_column(Boolean, default=False)
    error: Mapped[str | None] = mapped_column(Text)
    worker: Mapped[str | None] = mapped_column(String(128))
    lease_expires_at: Mapped[datetime | None]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    timings: Mapped[dict[str, Any] | None]
    policy_id: Mapped[int | None] = mapped_column(ForeignKey("policies.id", ondelete="SET NULL"))


class Drifter(Base):
    """A drifter in the registry; ``token_hash`` is the SHA-256 of its device secret."""

    __tablename__ = "drifters"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    path_choice_id: Mapped[int] = mapped_column(ForeignKey("path_choices.id", ondelete="CASCADE"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    token_hash: Mapped[str | None] = mapped_column(String(64), unique=True)
    token_created_at: Mapped[datetime | None]
    fixes_stored: Mapped[int] = mapped_column(default=0, server_default="0")
    """How many fixes are stored for it: raised by ingest in the transaction that stores
    them, so a statement that reads it with fixes sees the count of exactly those fixes."""


class TelemetryFix(Base):
    """One stored fix. ``(drifter, t, seq_key)`` identifies it, so a resent batch changes
    nothing; ``seq_key`` is the drifter's counter, or -1 when the protocol carries none."""

    __tablename__ = "fixes"
    __table_args__ = (UniqueConstraint("drifter_id", "t", "seq_key"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    drifter_id: Mapped[int] = mapped_column(ForeignKey("drifters.id", ondelete="CASCADE"))
    t: Mapped[datetime]
    seq_key: Mapped[int] = mapped_column(BigInteger)
    lat: Mapped[float] = mapped_column(Float)
    lon: Mapped[float] = mapped_column(Float)
    mode: Mapped[str] = mapped_column(String(8))
    policy_sha: Mapped[str | None] = mapped_column(String(64))
    battery_v: Mapped[float | None] = mapped_column(Float)
    hdop: Mapped[float | None] = mapped_column(Float)
    sats: Mapped[int | None] = mapped_column(Integer)
    protocol: Mapped[str] = mapped_column(String(8))
    received_at: Mapped[datetime] = mapped_column(default=utcnow)


class FleetEvent(Base):
    """Something an operator should know about a drifter, derived from its fixes."""

    __tablename__ = "events"
    __table_args__ = (UniqueConstraint("drifter_id", "kind", "t"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    drifter_id: Mapped[int] = mapped_column(ForeignKey("drifters.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(32))
    t: Mapped[datetime]
    detail: Mapped[dict[str, Any]]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    acknowledged_at: Mapped[datetime | None]
    acknowledged_by: Mapped[str | None] = mapped_column(String(64))


class Publication(Base):
    """A policy set frozen for the field: once a mission has one, drifter manifests serve its
    newest publication's policies (``app/services/manifest.py``), so a re-solve while drifters
    are out does not change what they download until a planner publishes again.

    ``override_reason`` and ``override_problems``: a planner published it despite those
    problems (outdated, uncertified or failing policies, uncovered parts of the cycle), for
    that reason; both None for a publication nothing was refused for."""

    __tablename__ = "publications"
    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(
        ForeignKey("missions.id", ondelete="CASCADE"), index=True
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(64))
    override_reason: Mapped[str | None] = mapped_column(String(500))
    override_problems: Mapped[list[Any] | None]
    entries: Mapped[list[PublicationEntry]] = relationship(
        cascade="all, delete-orphan", order_by="PublicationEntry.id"
    )


class PublicationEntry(Base):
    """The policy a publication serves for one (tidal window, path choice). ``current``: it
    was built from the mission's inputs as they were when published."""

    __tablename__ = "publication_entries"
    __table_args__ = (UniqueConstraint("publication_id", "window_id", "path_choice_id"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    publication_id: Mapped[int] = mapped_column(ForeignKey("publications.id", ondelete="CASCADE"))
    window_id: Mapped[int] = mapped_column(ForeignKey("tidal_windows.id", ondelete="CASCADE"))
    path_choice_id: Mapped[int] = mapped_column(ForeignKey("path_choices.id", ondelete="CASCADE"))
    policy_id: Mapped[int] = mapped_column(ForeignKey("policies.id", ondelete="CASCADE"))
    current: Mapped[bool] = mapped_column(Boolean)
