"""drifters.fixes_stored: how many fixes a drifter has, kept by ingest

Readers of a drifter's track (event derivation, the fleet summary) resume from where they
last stopped; this count, read in the same statement as the fixes since then, tells them
whether a fix earlier than that point arrived meanwhile (then they start over).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-16 20:50:00

"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0004"
down_revision: str | Sequence[str] | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Upgrade schema."""
    with op.batch_alter_table("drifters", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("fixes_stored", sa.Integer(), server_default="0", nullable=False)
        )
    op.execute(
        "UPDATE drifters SET fixes_stored = "
        "(SELECT count(*) FROM fixes WHERE fixes.drifter_id = drifters.id)"
    )


def downgrade() -> None:
    """Downgrade schema."""
    with op.batch_alter_table("drifters", schema=None) as batch_op:
        batch_op.drop_column("fixes_stored")
