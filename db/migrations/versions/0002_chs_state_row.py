"""chs_state: create its single row (version 0), so that no two nodes race to insert it

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-12 15:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    state = sa.table("chs_state", sa.column("id", sa.Integer), sa.column("version", sa.Integer),
                     sa.column("updated_at", sa.DateTime))
    connection = op.get_bind()
    if connection.execute(sa.text("SELECT COUNT(*) FROM chs_state WHERE id = 1")).scalar() == 0:
        op.bulk_insert(state, [{"id": 1, "version": 0,
                                "updated_at": _utc_now()}])


def downgrade() -> None:
    op.execute("DELETE FROM chs_state WHERE id = 1 AND version = 0")


def _utc_now():
    import datetime as dt

    return dt.datetime.now(dt.UTC).replace(tzinfo=None)
