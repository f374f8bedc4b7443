"""chs_state.library_version: which default library the index's library sources are

An index seeded before this column holds NULL: ``db.chs_store.seed_chs`` then replaces
its library sources once with the current default library's when the service seeds from
the default library (no ``chs_seed_path``), as it does when the library version grows;
with ``chs_seed_path`` set it takes the index as the file's (0).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17 13:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("chs_state") as batch:
        batch.add_column(sa.Column("library_version", sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("chs_state") as batch:
        batch.drop_column("library_version")
