"""publications.override_reason, override_problems: a publication made despite problems

A publication is refused while a policy it would freeze is outdated, uncertified or failing,
or part of the validity cycle has no window; a planner's override publishes it anyway and
these columns record why and what was overridden (both null otherwise, as for every
publication made before this revision).

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-17 10:00:00

"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0005"
down_revision: str | Sequence[str] | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Upgrade schema."""
    with op.batch_alter_table("publications", schema=None) as batch_op:
        batch_op.add_column(sa.Column("override_reason", sa.String(length=500), nullable=True))
        batch_op.add_column(sa.Column("override_problems", sa.JSON(), nullable=True))


def downgrade() -> None:
    """Downgrade schema."""
    with op.batch_alter_table("publications", schema=None) as batch_op:
        batch_op.drop_column("override_problems")
        batch_op.drop_column("override_reason")
