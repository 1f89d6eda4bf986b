"""missions.model_error: the bound of the modelled current's error, m/s

The solves fold it into the game (``V_shore`` with push ``a_push + model_error``, ``V_center``
at speed ``a_max − b_max − model_error``; docs/architecture.md, *Model error*). Missions made
before this revision get 0, which is what they were solved with.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-20 18:00:00

"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0006"
down_revision: str | Sequence[str] | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Upgrade schema."""
    with op.batch_alter_table("missions", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("model_error", sa.Float(), nullable=False, server_default="0")
        )


def downgrade() -> None:
    """Downgrade schema."""
    with op.batch_alter_table("missions", schema=None) as batch_op:
        batch_op.drop_column("model_error")
