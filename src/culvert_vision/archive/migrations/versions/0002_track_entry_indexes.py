"""Indexes on track_entries.inspection_id and .finding_id.

The benchmark's culvert page and an out-of-order import's rewind look track entries up by
inspection, the inspection page a finding's track by finding; PostgreSQL also needs the first
for ON DELETE CASCADE from inspections without a scan of every entry.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15
"""

from __future__ import annotations

from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_index("ix_track_entries_inspection_id", "track_entries", ["inspection_id"])
    op.create_index("ix_track_entries_finding_id", "track_entries", ["finding_id"])


def downgrade() -> None:
    op.drop_index("ix_track_entries_finding_id", table_name="track_entries")
    op.drop_index("ix_track_entries_inspection_id", table_name="track_entries")
