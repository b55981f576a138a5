"""Running sums of the reviews (``review_sums``), kept by database triggers.

One row per (reviewer, inspection, scene) that has any answer, with the integer counts and sums
of which that scene's RAR, CC and DDS are ratios: ROI verdicts (``rois``) and their agreement in
halves (Confirmed 2, Partially Confirmed 1, Not Confirmed 0), description scores
(``descriptions``, ``score_sum``), scene answers (0 or 1) and "missed" answers. The reviewer
group is not stored: the metrics join ``users`` for it, so changing a user's group changes the
metrics and cannot leave a stale sum behind. Integers add and subtract exactly, so the sums
never drift from the reviews; ``reviews.metrics_of`` reads them instead of every review.

Triggers, not application code, keep the sums, in the transaction of the change: every path
that writes reviews (the review pages, the JSON API, the CLI, a script with its own SQL, ON
DELETE CASCADE when a user or an inspection is removed) goes through the database, and only the
database sees the cascades. A finding's reviews are subtracted before the finding goes (its
scene is needed to find the row); a review deleted after its finding (a cascade) then finds no
finding and changes nothing. Rows of a removed inspection or user go by their own cascade.

SQLite copies a table in a batch migration (``render_as_batch``) and loses its triggers: a later
revision that batch-alters ``finding_reviews``, ``scene_reviews`` or ``findings`` must create
them again (:func:`create_triggers`).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

COUNTS = ("rois", "agreed_halves", "descriptions", "score_sum", "scene_answers", "missed")
#: The index the reviewers' means read: grouped by the first three, summing the rest.
REVIEWER_COUNTS = (
    "reviewer_id",
    "rois",
    "descriptions",
    "agreed_halves",
    "score_sum",
    "scene_answers",
    "missed",
)
NO_GROUP = "ungrouped"  # reviews.NO_GROUP: reviewers without a group are scored as one
SUMS, GROUP_SUMS = "review_sums", "review_group_sums"
KEYS = {
    SUMS: ("reviewer_id", "inspection_id", "scene"),
    GROUP_SUMS: ("reviewer_group", "inspection_id", "scene"),
}


def _finding_review_terms(r: str) -> dict[str, str]:
    """What one finding review (row ``r``: NEW or OLD) adds to its scene's row."""
    return {
        "rois": "1",
        "agreed_halves": (
            f"CASE {r}.verdict WHEN 'Confirmed' THEN 2 WHEN 'Partially Confirmed' THEN 1 ELSE 0 END"
        ),
        "descriptions": f"CASE WHEN {r}.description_score IS NULL THEN 0 ELSE 1 END",
        "score_sum": f"COALESCE({r}.description_score, 0)",
        "scene_answers": "0",
        "missed": "0",
    }


def _scene_review_terms(r: str) -> dict[str, str]:
    """What one scene review (row ``r``) adds to its scene's row."""
    zero = dict.fromkeys(COUNTS, "0")
    return {**zero, "scene_answers": "1", "missed": f"CASE WHEN {r}.missed THEN 1 ELSE 0 END"}


def _row_terms(r: str) -> dict[str, str]:
    """What one reviewer's row (of ``review_sums``) adds to its group's row."""
    return {c: f"{r}.{c}" for c in COUNTS}


def _add(
    table: str,
    terms: dict[str, str],
    key: str,
    source: str = "",
    extra: tuple[str, str] | None = None,
) -> str:
    """Insert into ``table`` or add to its row of ``key`` (its values, from ``source`` if
    given); ``extra``: one more column and its value, set on insert only."""
    ecol, eval_ = (f", {extra[0]}", f", {extra[1]}") if extra else ("", "")
    cols = ", ".join(terms)
    vals = ", ".join(terms.values())
    sets = ", ".join(f"{c} = {table}.{c} + excluded.{c}" for c in terms)
    keys = ", ".join(KEYS[table])
    row = f"SELECT {key}{eval_}, {vals} {source}" if source else f"VALUES ({key}{eval_}, {vals})"
    return (
        f"INSERT INTO {table} ({keys}{ecol}, {cols}) {row} "
        f"ON CONFLICT ({keys}) DO UPDATE SET {sets}"
    )


def _subtract(table: str, terms: dict[str, str], where: str) -> list[str]:
    """Subtract from the row of ``table`` that ``where`` picks, then drop it once nothing is
    left in it. An UPDATE, never an insert: a row already gone by a cascade stays gone."""
    sets = ", ".join(f"{c} = {c} - ({v})" for c, v in terms.items())
    return [
        f"UPDATE {table} SET {sets} WHERE {where}",
        f"DELETE FROM {table} WHERE {where} AND rois = 0 AND scene_answers = 0",
    ]


def _group_of(user_id: str) -> str:
    return f"(SELECT COALESCE(reviewer_group, '{NO_GROUP}') FROM users WHERE id = {user_id})"


def statements() -> dict[str, dict[str, list[str]]]:
    """Per table and event (``INSERT``, ``UPDATE``, ``DELETE``) the statements its trigger
    runs for one row; the same SQL on SQLite and PostgreSQL (the row as NEW and OLD). Reviews
    change their reviewer's rows of ``review_sums``; each change of a row there is passed on
    to its group's row of ``review_group_sums``; a reviewer's new group re-labels their rows
    (which passes them from the old group's rows to the new one's)."""
    fr_new = _add(
        SUMS,
        _finding_review_terms("NEW"),
        "NEW.reviewer_id, f.inspection_id, f.scene",
        "FROM findings f WHERE f.id = NEW.finding_id",
        extra=("reviewer_group", _group_of("NEW.reviewer_id")),
    )
    fr_old = _subtract(
        SUMS,
        _finding_review_terms("OLD"),
        "reviewer_id = OLD.reviewer_id"
        " AND inspection_id = (SELECT inspection_id FROM findings WHERE id = OLD.finding_id)"
        " AND scene = (SELECT scene FROM findings WHERE id = OLD.finding_id)",
    )
    sr_new = _add(
        SUMS,
        _scene_review_terms("NEW"),
        "NEW.reviewer_id, NEW.inspection_id, NEW.scene",
        extra=("reviewer_group", _group_of("NEW.reviewer_id")),
    )
    sr_old = _subtract(
        SUMS,
        _scene_review_terms("OLD"),
        "reviewer_id = OLD.reviewer_id AND inspection_id = OLD.inspection_id AND scene = OLD.scene",
    )
    # A finding about to go: each of its reviews (one per reviewer) leaves its reviewer's row.
    mine = "r.finding_id = OLD.id AND r.reviewer_id = review_sums.reviewer_id"
    gone = {
        c: f"(SELECT COALESCE(SUM({v}), 0) FROM finding_reviews r WHERE {mine})"
        for c, v in _finding_review_terms("r").items()
        if c in ("rois", "agreed_halves", "descriptions", "score_sum")
    }
    f_old = _subtract(
        SUMS,
        gone,
        "inspection_id = OLD.inspection_id AND scene = OLD.scene AND reviewer_id IN "
        "(SELECT reviewer_id FROM finding_reviews WHERE finding_id = OLD.id)",
    )
    g_key = "NEW.reviewer_group, NEW.inspection_id, NEW.scene"
    g_new = _add(GROUP_SUMS, _row_terms("NEW"), g_key)
    g_where = (
        "reviewer_group = OLD.reviewer_group AND inspection_id = OLD.inspection_id"
        " AND scene = OLD.scene"
    )
    g_old = _subtract(GROUP_SUMS, _row_terms("OLD"), g_where)
    # A row's change within its group passes on as a difference (an UPDATE: during a cascade
    # the group's row may be gone already, and must stay gone), and the group's row stays
    # even at zero (the reviewer's row may be at zero only between the two halves of a
    # review's change; it is dropped, and the group's row with it, when it is deleted). A
    # reviewer's new group takes the row whole.
    same = (
        "NEW.reviewer_group = OLD.reviewer_group AND NEW.inspection_id = OLD.inspection_id"
        " AND NEW.scene = OLD.scene"
    )
    g_change = [
        f"UPDATE {GROUP_SUMS} SET "
        + ", ".join(f"{c} = {c} + (NEW.{c} - OLD.{c})" for c in COUNTS)
        + f" WHERE {g_where} AND {same}",
        _subtract(GROUP_SUMS, _row_terms("OLD"), f"{g_where} AND NOT ({same})")[0],
        _add(GROUP_SUMS, _row_terms("NEW"), g_key, f"WHERE NOT ({same})"),
        f"{g_old[1]} AND NOT ({same})",
    ]
    relabel = (
        f"UPDATE {SUMS} SET reviewer_group = COALESCE(NEW.reviewer_group, '{NO_GROUP}') "
        "WHERE reviewer_id = NEW.id"
    )
    return {
        "finding_reviews": {
            "INSERT": [fr_new],
            # Old contribution out, new in, then the old row dropped if it is empty now.
            "UPDATE": [fr_old[0], fr_new, fr_old[1]],
            "DELETE": fr_old,
        },
        "scene_reviews": {
            "INSERT": [sr_new],
            "UPDATE": [sr_old[0], sr_new, sr_old[1]],
            "DELETE": sr_old,
        },
        "findings": {"DELETE": f_old},
        SUMS: {"INSERT": [g_new], "UPDATE": g_change, "DELETE": g_old},
        "users": {"UPDATE": [relabel]},
    }


def _trigger_name(table: str, event: str) -> str:
    return f"trg_review_sums_{table}_{event.lower()}"


def create_triggers() -> None:
    """The triggers that keep the sums (SQLite: one per table and event; PostgreSQL: one
    PL/pgSQL function per table and event)."""
    sqlite = op.get_bind().dialect.name == "sqlite"
    for table, events in statements().items():
        for event, body in events.items():
            name = _trigger_name(table, event)
            # Before a finding's delete (its reviews are still there to subtract); after
            # a review's change (the change is final and its finding visible).
            when = "BEFORE" if table == "findings" else "AFTER"
            what = f"{event} ON {table}"
            if table == "users":  # only a change of group matters
                what = f"UPDATE OF reviewer_group ON {table}"
            if sqlite:
                stmts = "".join(f"{b};\n" for b in body)
                op.execute(f"CREATE TRIGGER {name} {when} {what} FOR EACH ROW\nBEGIN\n{stmts}END")
                continue
            stmts = "".join(f"  {b};\n" for b in body)
            ret = "OLD" if when == "BEFORE" else "NULL"
            op.execute(
                f"CREATE FUNCTION {name}() RETURNS trigger LANGUAGE plpgsql AS $$\n"
                f"BEGIN\n{stmts}  RETURN {ret};\nEND\n$$"
            )
            op.execute(
                f"CREATE TRIGGER {name} {when} {what} FOR EACH ROW EXECUTE FUNCTION {name}()"
            )


def drop_triggers() -> None:
    sqlite = op.get_bind().dialect.name == "sqlite"
    for table, events in statements().items():
        for event in events:
            name = _trigger_name(table, event)
            if sqlite:
                op.execute(f"DROP TRIGGER IF EXISTS {name}")
            else:
                op.execute(f"DROP TRIGGER IF EXISTS {name} ON {table}")
                op.execute(f"DROP FUNCTION IF EXISTS {name}()")


def backfill() -> None:
    """The sums of the reviews already stored: the reviewers' rows (one INSERT of both kinds
    of review, grouped), then the groups' rows from those."""
    fr, sr = _finding_review_terms("r"), _scene_review_terms("r")
    cols = ", ".join(COUNTS)
    sums = ", ".join(f"SUM({c})" for c in COUNTS)
    key = ", ".join(KEYS[SUMS])
    op.execute(
        f"INSERT INTO {SUMS} ({key}, reviewer_group, {cols}) "
        f"SELECT a.reviewer_id, a.inspection_id, a.scene, "
        f"COALESCE(u.reviewer_group, '{NO_GROUP}'), {sums} FROM ("
        f"SELECT r.reviewer_id, f.inspection_id, f.scene, "
        + ", ".join(f"{fr[c]} AS {c}" for c in COUNTS)
        + " FROM finding_reviews r JOIN findings f ON f.id = r.finding_id"
        " UNION ALL SELECT r.reviewer_id, r.inspection_id, r.scene, "
        + ", ".join(f"{sr[c]} AS {c}" for c in COUNTS)
        + " FROM scene_reviews r) AS a JOIN users u ON u.id = a.reviewer_id"
        " GROUP BY a.reviewer_id, a.inspection_id, a.scene, u.reviewer_group"
    )
    gkey = ", ".join(KEYS[GROUP_SUMS])
    op.execute(
        f"INSERT INTO {GROUP_SUMS} ({gkey}, {cols}) SELECT {gkey}, {sums} FROM {SUMS} "
        f"GROUP BY {gkey}"
    )


def _counts() -> list[sa.Column[int]]:
    return [sa.Column(c, sa.Integer(), nullable=False, server_default="0") for c in COUNTS]


def upgrade() -> None:
    # The sums' foreign keys are checked at commit: PostgreSQL checks a row updated twice in
    # one transaction at once, and during an inspection's cascade its rows are updated (by
    # the triggers) after the inspection is gone, before the cascade removes them too.
    op.create_table(
        SUMS,
        sa.Column("reviewer_id", sa.Integer(), nullable=False),
        sa.Column("inspection_id", sa.Integer(), nullable=False),
        sa.Column("scene", sa.String(length=100), nullable=False),
        sa.Column("reviewer_group", sa.String(length=50), nullable=False),
        *_counts(),
        sa.ForeignKeyConstraint(
            ["inspection_id"],
            ["inspections.id"],
            name=op.f("fk_review_sums_inspection_id_inspections"),
            ondelete="CASCADE",
            deferrable=True,
            initially="DEFERRED",
        ),
        sa.ForeignKeyConstraint(
            ["reviewer_id"],
            ["users.id"],
            name=op.f("fk_review_sums_reviewer_id_users"),
            ondelete="CASCADE",
            deferrable=True,
            initially="DEFERRED",
        ),
        sa.PrimaryKeyConstraint(
            "reviewer_id", "inspection_id", "scene", name=op.f("pk_review_sums")
        ),
    )
    # A set of inspections' metrics (an inspection's, a culvert's page) read their rows; the
    # reviewers' means add up each reviewer's rows by their counts from this index alone.
    op.create_index("ix_review_sums_inspection_id", SUMS, ["inspection_id", "scene"])
    op.create_index("ix_review_sums_reviewer_counts", SUMS, list(REVIEWER_COUNTS))
    op.create_table(
        GROUP_SUMS,
        sa.Column("reviewer_group", sa.String(length=50), nullable=False),
        sa.Column("inspection_id", sa.Integer(), nullable=False),
        sa.Column("scene", sa.String(length=100), nullable=False),
        *_counts(),
        sa.ForeignKeyConstraint(
            ["inspection_id"],
            ["inspections.id"],
            name=op.f("fk_review_group_sums_inspection_id_inspections"),
            ondelete="CASCADE",
            deferrable=True,
            initially="DEFERRED",
        ),
        sa.PrimaryKeyConstraint(
            "reviewer_group", "inspection_id", "scene", name=op.f("pk_review_group_sums")
        ),
    )
    op.create_index("ix_review_group_sums_inspection_id", GROUP_SUMS, ["inspection_id"])
    backfill()
    create_triggers()


def downgrade() -> None:
    drop_triggers()
    op.drop_index("ix_review_group_sums_inspection_id", table_name=GROUP_SUMS)
    op.drop_table(GROUP_SUMS)
    op.drop_index("ix_review_sums_reviewer_counts", table_name=SUMS)
    op.drop_index("ix_review_sums_inspection_id", table_name=SUMS)
    op.drop_table(SUMS)
