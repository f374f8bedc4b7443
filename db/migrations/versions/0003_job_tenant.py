"""jobs.tenant: the owner of each job, with indexes for listings, limits and fair claims

Rows from before tenants belong to the tenant an old-form key maps to
(``key_<first 12 hex of its sha256>``, see ``service.deps.parse_keys``).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15 19:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("tenant", sa.String(length=64), nullable=False,
                                   server_default=""))
    op.execute("UPDATE jobs SET tenant = 'key_' || substr(client_key_hash, 1, 12) "
               "WHERE tenant = ''")
    op.create_index("ix_jobs_tenant_created", "jobs", ["tenant", "created_at"])
    op.create_index("ix_jobs_tenant_status", "jobs", ["tenant", "status"])
    op.create_index("ix_jobs_tenant_started", "jobs", ["tenant", "started_at"])


def downgrade() -> None:
    op.drop_index("ix_jobs_tenant_started", table_name="jobs")
    op.drop_index("ix_jobs_tenant_status", table_name="jobs")
    op.drop_index("ix_jobs_tenant_created", table_name="jobs")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("tenant")
