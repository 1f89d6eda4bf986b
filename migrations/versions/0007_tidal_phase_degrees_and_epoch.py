"""Tidal phase in degrees everywhere, and each mission's tidal reference

A synthetic window flow's ``phase`` was in cycles of the M2 tide, [0, 1); it is now in degrees,
[0, 360), the unit of a ``tidal_phase`` validity: stored phases are multiplied by 360 (and
divided back on downgrade). ``missions.tidal_epoch`` is the ISO-8601 UTC instant of phase 0°
(peak ebb discharge); missions made before this revision get the UNIX epoch,
1970-01-01T00:00:00Z, which states no tide of theirs (docs/architecture.md, *Tidal phase*).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-20 21:30:00

"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0007"
down_revision: str | Sequence[str] | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_WINDOWS = sa.table("tidal_windows", sa.column("id", sa.Integer), sa.column("flow", sa.JSON))


def _scale_phases(factor: float) -> None:
    connection = op.get_bind()
    rows = connection.execute(sa.select(_WINDOWS.c.id, _WINDOWS.c.flow)).all()
    for row_id, flow in rows:
        if not isinstance(flow, dict) or flow.get("kind") != "synthetic" or "phase" not in flow:
            continue
        phase = flow["phase"]
        if isinstance(phase, bool) or not isinstance(phase, int | float):
            continue
        flow = {**flow, "phase": float(phase) * factor}
        connection.execute(sa.update(_WINDOWS).where(_WINDOWS.c.id == row_id).values(flow=flow))


def upgrade() -> None:
    """Upgrade schema."""
    with op.batch_alter_table("missions", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column(
                "tidal_epoch",
                sa.String(length=40),
                nullable=False,
                server_default="1970-01-01T00:00:00Z",
            )
        )
    _scale_phases(360.0)


def downgrade() -> None:
    """Downgrade schema."""
    _scale_phases(1.0 / 360.0)
    with op.batch_alter_table("missions", schema=None) as batch_op:
        batch_op.drop_column("tidal_epoch")
