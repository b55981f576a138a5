"""Covering indexes for the reviewer metrics added up in SQL.

``reviews.metrics_of`` groups every review by its finding's inspection and scene: with
these the database reads the reviews' verdicts and scores and the findings' scenes from
indexes, not each finding's wide row (its findings.json entry), and the scene answers from
one index.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15
"""

from __future__ import annotations

from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_index("ix_findings_id_scene", "findings", ["id", "inspection_id", "scene"])
    op.create_index(
        "ix_finding_reviews_metrics",
        "finding_reviews",
        ["finding_id", "reviewer_id", "verdict", "description_score"],
    )
    op.create_index(
        "ix_scene_reviews_metrics",
        "scene_reviews",
        ["reviewer_id", "inspection_id", "scene", "missed"],
    )


def downgrade() -> None:
    op.drop_index("ix_scene_reviews_metrics", table_name="scene_reviews")
    op.drop_index("ix_finding_reviews_metrics", table_name="finding_reviews")
    op.drop_index("ix_findings_id_scene", table_name="findings")
