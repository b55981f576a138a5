"""A version number of the review metrics, counted up by the database on every change of the
running sums (``review_group_sums``, revision 0004): the metrics cache's fingerprint reads this
one row instead of counting every review and scanning for the last change (which grew with the
archive and missed a script's ``UPDATE`` that left ``updated_at`` alone).

Every change that moves a metric passes through ``review_group_sums`` (0004's triggers carry
reviews saved anywhere, cascades and a reviewer's change of group there), so a trigger on that
table alone sees them all: SQLite one per event and row (an update in place), PostgreSQL one
per statement that bumps the version once per transaction.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-15
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

TABLE = "review_metrics_version"
TRIGGER = "trg_review_metrics_version"
BUMP = f"UPDATE {TABLE} SET version = version + 1 WHERE id = 1"
EVENTS = ("INSERT", "UPDATE", "DELETE")
FLAG = "culvert_vision.review_metrics_bumped"


def upgrade() -> None:
    op.create_table(
        TABLE,
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("version", sa.BigInteger(), server_default="0", nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f(f"pk_{TABLE}")),
    )
    op.execute(f"INSERT INTO {TABLE} (id, version) VALUES (1, 0)")
    if op.get_bind().dialect.name == "sqlite":
        for event in EVENTS:
            op.execute(
                f"CREATE TRIGGER {TRIGGER}_{event.lower()} AFTER {event} ON review_group_sums "
                f"FOR EACH ROW\nBEGIN\n{BUMP};\nEND"
            )
        return
    # Once per transaction (a transaction-local flag): readers see the new version with all
    # of the transaction's changes, and a bulk write does not update the one row thousands of
    # times (each update of a row already updated in the same transaction walks the chain of
    # its versions: quadratic).
    op.execute(
        f"CREATE FUNCTION {TRIGGER}() RETURNS trigger LANGUAGE plpgsql AS $$\n"
        f"BEGIN\n"
        f"  IF current_setting('{FLAG}', true) IS DISTINCT FROM 'bumped' THEN\n"
        f"    {BUMP};\n"
        f"    PERFORM set_config('{FLAG}', 'bumped', true);\n"
        f"  END IF;\n"
        f"  RETURN NULL;\nEND\n$$"
    )
    op.execute(
        f"CREATE TRIGGER {TRIGGER} AFTER {' OR '.join(EVENTS)} ON review_group_sums "
        f"FOR EACH STATEMENT EXECUTE FUNCTION {TRIGGER}()"
    )


def downgrade() -> None:
    if op.get_bind().dialect.name == "sqlite":
        for event in EVENTS:
            op.execute(f"DROP TRIGGER IF EXISTS {TRIGGER}_{event.lower()}")
    else:
        op.execute(f"DROP TRIGGER IF EXISTS {TRIGGER} ON review_group_sums")
        op.execute(f"DROP FUNCTION IF EXISTS {TRIGGER}()")
    op.drop_table(TABLE)
