"""Initial schema: culverts, inspections, files, blobs, frames, close-ups, findings, tracks,
reviews, users, sessions and API tokens.

Revision ID: 0001
Revises: (none)
Create Date: 2026-12-15
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "archive_settings",
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("value", sa.Text(), nullable=False),
        sa.PrimaryKeyConstraint("key", name=op.f("pk_archive_settings")),
    )
    op.create_table(
        "blobs",
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("stored_path", sa.String(length=200), nullable=False),
        sa.Column("encoding", sa.String(length=20), nullable=False),
        sa.Column("media_type", sa.String(length=100), nullable=False),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.Column("stored_bytes", sa.Integer(), nullable=False),
        sa.Column("width", sa.Integer(), nullable=True),
        sa.Column("height", sa.Integer(), nullable=True),
        sa.Column("pixels_sha256", sa.String(length=64), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("sha256", name=op.f("pk_blobs")),
    )
    op.create_table(
        "culverts",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("owner", sa.String(length=200), nullable=True),
        sa.Column("asset_id", sa.String(length=100), nullable=True),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("length_m", sa.Float(), nullable=False),
        sa.Column("diameter_m", sa.Float(), nullable=False),
        sa.Column("inlet_lat_deg", sa.Float(), nullable=True),
        sa.Column("inlet_lon_deg", sa.Float(), nullable=True),
        sa.Column("outlet_lat_deg", sa.Float(), nullable=True),
        sa.Column("outlet_lon_deg", sa.Float(), nullable=True),
        sa.Column("azimuth_deg", sa.Float(), nullable=True),
        sa.Column("scene", sa.String(length=100), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_culverts")),
    )
    with op.batch_alter_table("culverts", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_culverts_asset_id"), ["asset_id"], unique=False)

    op.create_table(
        "users",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("username", sa.String(length=100), nullable=False),
        sa.Column("display_name", sa.String(length=200), nullable=True),
        sa.Column("email", sa.String(length=200), nullable=True),
        sa.Column("password_hash", sa.String(length=255), nullable=False),
        sa.Column("role", sa.String(length=20), nullable=False),
        sa.Column("reviewer_group", sa.String(length=50), nullable=True),
        sa.Column("disabled", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_users")),
        sa.UniqueConstraint("username", name=op.f("uq_users_username")),
    )
    op.create_table(
        "api_tokens",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=False),
        sa.Column("token_hash", sa.String(length=64), nullable=False),
        sa.Column("prefix", sa.String(length=8), nullable=False),
        sa.Column("role", sa.String(length=20), nullable=False),
        sa.Column("created_by", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_used_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("revoked_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["created_by"],
            ["users.id"],
            name=op.f("fk_api_tokens_created_by_users"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_api_tokens")),
        sa.UniqueConstraint("token_hash", name=op.f("uq_api_tokens_token_hash")),
    )
    op.create_table(
        "auth_sessions",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.Column("csrf_token", sa.String(length=100), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["user_id"],
            ["users.id"],
            name=op.f("fk_auth_sessions_user_id_users"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_auth_sessions")),
    )
    with op.batch_alter_table("auth_sessions", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_auth_sessions_expires_at"), ["expires_at"], unique=False
        )
        batch_op.create_index(batch_op.f("ix_auth_sessions_user_id"), ["user_id"], unique=False)

    op.create_table(
        "culvert_sections",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("culvert_id", sa.String(length=64), nullable=False),
        sa.Column("x_start_m", sa.Float(), nullable=False),
        sa.Column("x_end_m", sa.Float(), nullable=False),
        sa.Column("material", sa.String(length=64), nullable=False),
        sa.Column("note", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["culvert_id"],
            ["culverts.id"],
            name=op.f("fk_culvert_sections_culvert_id_culverts"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_culvert_sections")),
        sa.UniqueConstraint(
            "culvert_id", "x_start_m", name=op.f("uq_culvert_sections_culvert_id_x_start_m")
        ),
    )
    op.create_table(
        "inspections",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("culvert_id", sa.String(length=64), nullable=False),
        sa.Column("mission_id", sa.String(length=200), nullable=False),
        sa.Column("run_name", sa.String(length=200), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("imported_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("imported_by", sa.Integer(), nullable=True),
        sa.Column("manifest_sha256", sa.String(length=64), nullable=False),
        sa.Column("status", sa.String(length=32), nullable=False),
        sa.Column("scene", sa.String(length=100), nullable=True),
        sa.Column("length_covered_m", sa.Float(), nullable=True),
        sa.Column("radius_m", sa.Float(), nullable=False),
        sa.Column("center_y_m", sa.Float(), nullable=False),
        sa.Column("center_z_m", sa.Float(), nullable=False),
        sa.Column("circle_source", sa.String(length=200), nullable=False),
        sa.Column("offset_m", sa.Float(), nullable=False),
        sa.Column("offset", sa.JSON(), nullable=False),
        sa.Column("n_findings", sa.Integer(), nullable=False),
        sa.Column("n_frames", sa.Integer(), nullable=False),
        sa.Column("n_closeups", sa.Integer(), nullable=False),
        sa.Column("run_bytes", sa.Integer(), nullable=False),
        sa.Column("store_bytes_added", sa.Integer(), nullable=False),
        sa.Column("mission", sa.JSON(), nullable=False),
        sa.Column("summary", sa.JSON(), nullable=False),
        sa.Column("notes", sa.JSON(), nullable=False),
        sa.Column("track_counts", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["culvert_id"],
            ["culverts.id"],
            name=op.f("fk_inspections_culvert_id_culverts"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["imported_by"],
            ["users.id"],
            name=op.f("fk_inspections_imported_by_users"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_inspections")),
        sa.UniqueConstraint("mission_id", name=op.f("uq_inspections_mission_id")),
    )
    with op.batch_alter_table("inspections", schema=None) as batch_op:
        batch_op.create_index("ix_inspections_culvert_seq", ["culvert_id", "seq"], unique=False)

    op.create_table(
        "tracks",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("culvert_id", sa.String(length=64), nullable=False),
        sa.Column("track_key", sa.String(length=16), nullable=False),
        sa.Column("first_seq", sa.Integer(), nullable=False),
        sa.Column("last_seen_seq", sa.Integer(), nullable=True),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("kind", sa.String(length=32), nullable=True),
        sa.Column("label", sa.String(length=32), nullable=True),
        sa.Column("x_min_m", sa.Float(), nullable=False),
        sa.Column("x_max_m", sa.Float(), nullable=False),
        sa.Column("angle_start_rad", sa.Float(), nullable=False),
        sa.Column("angle_end_rad", sa.Float(), nullable=False),
        sa.Column("clock", sa.Float(), nullable=True),
        sa.Column("ever_confirmed", sa.Boolean(), nullable=False),
        sa.Column("area_growth_since_first", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(
            ["culvert_id"],
            ["culverts.id"],
            name=op.f("fk_tracks_culvert_id_culverts"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_tracks")),
        sa.UniqueConstraint("culvert_id", "track_key", name=op.f("uq_tracks_culvert_id_track_key")),
    )
    op.create_table(
        "closeups",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("inspection_id", sa.Integer(), nullable=False),
        sa.Column("path", sa.String(length=500), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=True),
        sa.Column("pan_deg", sa.Float(), nullable=True),
        sa.Column("tilt_deg", sa.Float(), nullable=True),
        sa.Column("x_m", sa.Float(), nullable=True),
        sa.Column("T_S_C", sa.JSON(), nullable=True),
        sa.Column("camera", sa.JSON(), nullable=True),
        sa.ForeignKeyConstraint(
            ["inspection_id"],
            ["inspections.id"],
            name=op.f("fk_closeups_inspection_id_inspections"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["sha256"], ["blobs.sha256"], name=op.f("fk_closeups_sha256_blobs")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_closeups")),
        sa.UniqueConstraint("inspection_id", "path", name=op.f("uq_closeups_inspection_id_path")),
    )
    with op.batch_alter_table("closeups", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_closeups_sha256"), ["sha256"], unique=False)

    op.create_table(
        "findings",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("inspection_id", sa.Integer(), nullable=False),
        sa.Column("finding_key", sa.String(length=100), nullable=False),
        sa.Column("scene", sa.String(length=100), nullable=False),
        sa.Column("waypoint", sa.Integer(), nullable=True),
        sa.Column("label", sa.String(length=32), nullable=True),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("description", sa.Text(), nullable=True),
        sa.Column("rationale", sa.Text(), nullable=False),
        sa.Column("confidence", sa.Float(), nullable=True),
        sa.Column("x_m", sa.Float(), nullable=True),
        sa.Column("clock", sa.Float(), nullable=True),
        sa.Column("clock_label", sa.String(length=32), nullable=True),
        sa.Column("x_min_m", sa.Float(), nullable=True),
        sa.Column("x_max_m", sa.Float(), nullable=True),
        sa.Column("angle_start_rad", sa.Float(), nullable=True),
        sa.Column("angle_end_rad", sa.Float(), nullable=True),
        sa.Column("size_along_m", sa.Float(), nullable=True),
        sa.Column("size_around_m", sa.Float(), nullable=True),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["inspection_id"],
            ["inspections.id"],
            name=op.f("fk_findings_inspection_id_inspections"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_findings")),
        sa.UniqueConstraint(
            "inspection_id", "finding_key", name=op.f("uq_findings_inspection_id_finding_key")
        ),
    )
    with op.batch_alter_table("findings", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_findings_kind"), ["kind"], unique=False)

    op.create_table(
        "frames",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("inspection_id", sa.Integer(), nullable=False),
        sa.Column("path", sa.String(length=500), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=True),
        sa.Column("waypoint", sa.Integer(), nullable=True),
        sa.Column("x_m", sa.Float(), nullable=True),
        sa.Column("answered", sa.Boolean(), nullable=False),
        sa.Column("T_S_C", sa.JSON(), nullable=True),
        sa.Column("camera", sa.JSON(), nullable=True),
        sa.ForeignKeyConstraint(
            ["inspection_id"],
            ["inspections.id"],
            name=op.f("fk_frames_inspection_id_inspections"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(["sha256"], ["blobs.sha256"], name=op.f("fk_frames_sha256_blobs")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_frames")),
        sa.UniqueConstraint("inspection_id", "path", name=op.f("uq_frames_inspection_id_path")),
    )
    with op.batch_alter_table("frames", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_frames_sha256"), ["sha256"], unique=False)

    op.create_table(
        "inspection_files",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("inspection_id", sa.Integer(), nullable=False),
        sa.Column("path", sa.String(length=500), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("size_bytes", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["inspection_id"],
            ["inspections.id"],
            name=op.f("fk_inspection_files_inspection_id_inspections"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["sha256"], ["blobs.sha256"], name=op.f("fk_inspection_files_sha256_blobs")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_inspection_files")),
        sa.UniqueConstraint(
            "inspection_id", "path", name=op.f("uq_inspection_files_inspection_id_path")
        ),
    )
    with op.batch_alter_table("inspection_files", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_inspection_files_sha256"), ["sha256"], unique=False)

    op.create_table(
        "scene_reviews",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("inspection_id", sa.Integer(), nullable=False),
        sa.Column("scene", sa.String(length=100), nullable=False),
        sa.Column("reviewer_id", sa.Integer(), nullable=False),
        sa.Column("missed", sa.Boolean(), nullable=False),
        sa.Column("comment", sa.Text(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["inspection_id"],
            ["inspections.id"],
            name=op.f("fk_scene_reviews_inspection_id_inspections"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["reviewer_id"],
            ["users.id"],
            name=op.f("fk_scene_reviews_reviewer_id_users"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_scene_reviews")),
        sa.UniqueConstraint(
            "reviewer_id",
            "inspection_id",
            "scene",
            name=op.f("uq_scene_reviews_reviewer_id_inspection_id_scene"),
        ),
    )
    with op.batch_alter_table("scene_reviews", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_scene_reviews_inspection_id"), ["inspection_id"], unique=False
        )

    op.create_table(
        "finding_closeups",
        sa.Column("finding_id", sa.Integer(), nullable=False),
        sa.Column("closeup_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["closeup_id"],
            ["closeups.id"],
            name=op.f("fk_finding_closeups_closeup_id_closeups"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["finding_id"],
            ["findings.id"],
            name=op.f("fk_finding_closeups_finding_id_findings"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("finding_id", "closeup_id", name=op.f("pk_finding_closeups")),
    )
    op.create_table(
        "finding_reviews",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("finding_id", sa.Integer(), nullable=False),
        sa.Column("reviewer_id", sa.Integer(), nullable=False),
        sa.Column("verdict", sa.String(length=32), nullable=False),
        sa.Column("description_score", sa.Integer(), nullable=True),
        sa.Column("comment", sa.Text(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["finding_id"],
            ["findings.id"],
            name=op.f("fk_finding_reviews_finding_id_findings"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["reviewer_id"],
            ["users.id"],
            name=op.f("fk_finding_reviews_reviewer_id_users"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_finding_reviews")),
        sa.UniqueConstraint(
            "reviewer_id", "finding_id", name=op.f("uq_finding_reviews_reviewer_id_finding_id")
        ),
    )
    with op.batch_alter_table("finding_reviews", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_finding_reviews_finding_id"), ["finding_id"], unique=False
        )

    op.create_table(
        "track_entries",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("track_id", sa.Integer(), nullable=False),
        sa.Column("inspection_id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("finding_id", sa.Integer(), nullable=True),
        sa.Column("label", sa.String(length=32), nullable=True),
        sa.Column("kind", sa.String(length=32), nullable=True),
        sa.Column("x_ref_m", sa.Float(), nullable=True),
        sa.Column("clock", sa.Float(), nullable=True),
        sa.Column("x_min_m", sa.Float(), nullable=True),
        sa.Column("x_max_m", sa.Float(), nullable=True),
        sa.Column("angle_start_rad", sa.Float(), nullable=True),
        sa.Column("angle_end_rad", sa.Float(), nullable=True),
        sa.Column("area_m2", sa.Float(), nullable=True),
        sa.Column("area_ratio", sa.Float(), nullable=True),
        sa.Column("coverage", sa.Float(), nullable=True),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["finding_id"],
            ["findings.id"],
            name=op.f("fk_track_entries_finding_id_findings"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["inspection_id"],
            ["inspections.id"],
            name=op.f("fk_track_entries_inspection_id_inspections"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["track_id"],
            ["tracks.id"],
            name=op.f("fk_track_entries_track_id_tracks"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_track_entries")),
        sa.UniqueConstraint(
            "track_id", "inspection_id", name=op.f("uq_track_entries_track_id_inspection_id")
        ),
    )


def downgrade() -> None:
    op.drop_table("track_entries")
    with op.batch_alter_table("finding_reviews", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_finding_reviews_finding_id"))

    op.drop_table("finding_reviews")
    op.drop_table("finding_closeups")
    with op.batch_alter_table("scene_reviews", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_scene_reviews_inspection_id"))

    op.drop_table("scene_reviews")
    with op.batch_alter_table("inspection_files", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_inspection_files_sha256"))

    op.drop_table("inspection_files")
    with op.batch_alter_table("frames", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_frames_sha256"))

    op.drop_table("frames")
    with op.batch_alter_table("findings", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_findings_kind"))

    op.drop_table("findings")
    with op.batch_alter_table("closeups", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_closeups_sha256"))

    op.drop_table("closeups")
    op.drop_table("tracks")
    with op.batch_alter_table("inspections", schema=None) as batch_op:
        batch_op.drop_index("ix_inspections_culvert_seq")

    op.drop_table("inspections")
    op.drop_table("culvert_sections")
    with op.batch_alter_table("auth_sessions", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_auth_sessions_user_id"))
        batch_op.drop_index(batch_op.f("ix_auth_sessions_expires_at"))

    op.drop_table("auth_sessions")
    op.drop_table("api_tokens")
    op.drop_table("users")
    with op.batch_alter_table("culverts", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_culverts_asset_id"))

    op.drop_table("culverts")
    op.drop_table("blobs")
    op.drop_table("archive_settings")
