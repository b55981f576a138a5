"""Reviews stored in the archive, and the paper's RAR, CC and DDS computed from them with the
``review-score`` maths (:func:`culvert_vision.report.review.score_answers`).

A reviewer's verdict on a finding answers the sheet's ``roi`` question (Confirmed 1, Partially
Confirmed 0.5, Not Confirmed 0: agreement with the VLM's reasoning), its 1-3 description score
the ``description`` question, and "significant defects missed?" per scene the ``scene``
question. Scenes are keyed ``mission/scene`` as in the sheets, so inspections never collide.
Reviewers without a group are scored as the group ``ungrouped``.

The metrics read running sums that the database keeps in the transaction of every change
(revision 0004's triggers: reviews saved here, through the API or the CLI, by a script's own
SQL, or removed by a cascade; a reviewer's group changing), so a page reads one row per group
and scene, not every review; :func:`metrics_from_reviews` adds the same up from the reviews
themselves and is the reference the sums are tested against. The review sheet download
streams (:func:`iter_stored_answers`, :func:`sheet_csv_chunks`).

Concurrency, enforced by the database: every transaction that writes reviews first locks the
metrics version row (:func:`lock_review_writes`), the one row each such write updates anyway
(revision 0006's trigger), so review writes queue in one order instead of deadlocking on the
sums' rows, and a reviewer's first save from two tabs at once finds the other's row instead of
failing on the unique key. An edit that names the version it was made from
(``base_updated_at``) is refused with :class:`Conflict` (409) when the review changed since:
one edit wins, the other is told, none is lost silently.
"""

from __future__ import annotations

import csv
import io
import itertools
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from fractions import Fraction
from typing import Any

from sqlalchemy import Float, case, cast, func, literal, select, union_all
from sqlalchemy.orm import Session

from culvert_vision.archive.errors import ArchiveError, Conflict, Forbidden
from culvert_vision.archive.models import (
    VERDICTS,
    Finding,
    FindingReview,
    Inspection,
    ReviewGroupSums,
    ReviewMetricsVersion,
    ReviewSums,
    SceneReview,
    User,
)
from culvert_vision.report.findings import _csv_safe
from culvert_vision.report.review import (
    SHEET_COLUMNS,
    Answer,
    SceneSums,
    score_answers,
    summarise,
)

#: What a verdict counts for in RAR (agreement with the proposal's reasoning).
VERDICT_VALUE: dict[str, float] = {
    "Confirmed": 1.0,
    "Partially Confirmed": 0.5,
    "Not Confirmed": 0.0,
}
#: The same as a sheet's answer (``review-score`` reads "partially" as 0.5).
VERDICT_ANSWER = {"Confirmed": "yes", "Partially Confirmed": "partially", "Not Confirmed": "no"}
NO_GROUP = "ungrouped"
#: ``base_updated_at`` of an edit made where there was no review yet
NEW_REVIEW = "new"
MAX_COMMENT = 4000


def check_verdict(v: str) -> str:
    if v not in VERDICTS:
        raise ArchiveError(f"verdict {v!r}: use one of {', '.join(VERDICTS)}")
    return v


def check_score(v: Any) -> int | None:
    if v is None or v == "":
        return None
    try:
        n = int(v)
    except (TypeError, ValueError):
        raise ArchiveError(f"description score {v!r}: use 1, 2 or 3") from None
    if n not in (1, 2, 3):
        raise ArchiveError(f"description score {v!r}: use 1, 2 or 3")
    return n


def check_comment(v: Any) -> str:
    text = "" if v is None else str(v)
    if len(text) > MAX_COMMENT:
        raise ArchiveError(f"a comment has at most {MAX_COMMENT} characters ({len(text)} given)")
    return text


def can_review(user: User) -> bool:
    return user.role in ("reviewer", "admin")


def lock_review_writes(s: Session) -> None:
    """Take the review writers' lock (module docstring): on PostgreSQL the metrics version
    row ``FOR UPDATE``, held to the end of the transaction; SQLite's write transactions are
    one at a time already."""
    if s.get_bind().dialect.name == "postgresql":
        s.execute(
            select(ReviewMetricsVersion.id).where(ReviewMetricsVersion.id == 1).with_for_update()
        )


def _unchanged(row: FindingReview | None, base: str) -> bool:
    """Whether ``row`` is the version ``base`` names ("new": no review yet)."""
    if base == NEW_REVIEW:
        return row is None
    return row is not None and same_version(row.updated_at, base)


def same_version(stored: datetime, given: str) -> bool:
    """Whether ``given`` (an ``updated_at`` as the API wrote it) is ``stored``."""
    try:
        g = datetime.fromisoformat(given)
    except ValueError:
        raise ArchiveError(
            f"base_updated_at {given!r} is not a time: send the review's updated_at as read"
        ) from None
    a, b = (
        (stored.replace(tzinfo=UTC) if stored.tzinfo is None else stored),
        (g.replace(tzinfo=UTC) if g.tzinfo is None else g),
    )
    return a == b


def save_finding_review(
    s: Session,
    user: User,
    finding_id: int,
    verdict: str,
    description_score: Any = None,
    comment: Any = "",
    *,
    base_updated_at: str | None = None,
) -> FindingReview:
    """Create or change ``user``'s own review of a finding; with ``base_updated_at`` (the
    version the edit was made from, :data:`NEW_REVIEW` where there was none) a review changed
    since is refused (:class:`Conflict`)."""
    if not can_review(user):
        raise Forbidden(f"{user.role}s do not review; a reviewer or admin account does")
    lock_review_writes(s)
    if s.get(Finding, finding_id) is None:
        raise ArchiveError(f"no finding with id {finding_id}")
    row = s.scalar(
        select(FindingReview).where(
            FindingReview.reviewer_id == user.id, FindingReview.finding_id == finding_id
        )
    )
    if base_updated_at is not None and not _unchanged(row, base_updated_at):
        now = "it is not there" if row is None else f"it is at {row.updated_at.isoformat()}"
        raise Conflict(
            f"review of finding {finding_id} changed since {base_updated_at} ({now}): read it "
            "again and make the edit on what is there now"
        )
    if row is None:
        row = FindingReview(finding_id=finding_id, reviewer_id=user.id)
        s.add(row)
    row.verdict = check_verdict(verdict)
    row.description_score = check_score(description_score)
    row.comment = check_comment(comment)
    row.updated_at = datetime.now(UTC)
    s.flush()
    return row


def save_scene_review(
    s: Session, user: User, inspection_id: int, scene: str, missed: bool, comment: Any = ""
) -> SceneReview:
    """Create or change ``user``'s own answer to "significant defects missed?" for a scene."""
    if not can_review(user):
        raise Forbidden(f"{user.role}s do not review; a reviewer or admin account does")
    lock_review_writes(s)
    scenes = set(
        s.scalars(select(Finding.scene).where(Finding.inspection_id == inspection_id)).all()
    )
    if scene not in scenes:
        raise ArchiveError(f"inspection {inspection_id} has no scene {scene!r}")
    row = s.scalar(
        select(SceneReview).where(
            SceneReview.reviewer_id == user.id,
            SceneReview.inspection_id == inspection_id,
            SceneReview.scene == scene,
        )
    )
    if row is None:
        row = SceneReview(inspection_id=inspection_id, scene=scene, reviewer_id=user.id)
        s.add(row)
    row.missed = bool(missed)
    row.comment = check_comment(comment)
    row.updated_at = datetime.now(UTC)
    s.flush()
    return row


def own_review(s: Session, user: User, review_id: int) -> FindingReview:
    """A finding review the user may change: only its author's (403 for anyone else); the
    review writers' lock is taken first (the caller changes or deletes it)."""
    lock_review_writes(s)
    row = s.get(FindingReview, review_id)
    if row is None:
        raise ArchiveError(f"no review with id {review_id}")
    if row.reviewer_id != user.id:
        raise Forbidden("this review is another reviewer's: you may read and change only your own")
    return row


def visible_reviewer(user: User) -> int | None:
    """Whose reviews a user may list: a reviewer only their own (their id), others all."""
    return user.id if user.role == "reviewer" else None


@dataclass(frozen=True)
class StoredAnswer:
    """One stored review as a sheet row (and as :class:`Answer` for the scores)."""

    reviewer: str
    group: str
    mission: str
    scene: str
    item: str
    roi_id: str
    x_m: float | None
    clock: str
    text: str
    answer: str
    value: float | None

    def as_answer(self) -> Answer:
        return Answer(
            self.reviewer,
            self.group,
            f"{self.mission}/{self.scene}",
            self.item,
            self.roi_id,
            self.value,
        )


def stored_answers(
    s: Session,
    *,
    inspection_ids: Sequence[int] | None = None,
    reviewer_id: int | None = None,
) -> list[StoredAnswer]:
    """Every stored review (of the inspections, of one reviewer) as sheet answers."""
    return list(iter_stored_answers(s, inspection_ids=inspection_ids, reviewer_id=reviewer_id))


#: Rows a streamed download fetches from the database at a time (a server-side cursor on
#: PostgreSQL), and sheet rows per chunk it sends.
STREAM_ROWS = 1000


def iter_stored_answers(
    s: Session,
    *,
    inspection_ids: Sequence[int] | None = None,
    reviewer_id: int | None = None,
) -> Iterator[StoredAnswer]:
    """:func:`stored_answers` one by one, fetched :data:`STREAM_ROWS` rows at a time (finding
    reviews, then scene answers): memory stays the same whatever the archive holds."""
    # Columns, not entities: a finding's row carries its whole findings.json entry, and
    # loading tens of thousands of them as objects took seconds.
    q = (
        select(
            FindingReview.verdict,
            FindingReview.description_score,
            Finding.scene,
            Finding.finding_key,
            Finding.x_m,
            Finding.clock,
            Finding.clock_label,
            Finding.rationale,
            Finding.description,
            Inspection.mission_id,
            User.username,
            User.reviewer_group,
        )
        .select_from(FindingReview)
        .join(Finding, FindingReview.finding_id == Finding.id)
        .join(Inspection, Finding.inspection_id == Inspection.id)
        .join(User, FindingReview.reviewer_id == User.id)
        .order_by(Inspection.id, Finding.scene, Finding.x_m, Finding.finding_key, User.username)
    )
    sq = (
        select(
            SceneReview.scene,
            SceneReview.missed,
            Inspection.mission_id,
            User.username,
            User.reviewer_group,
        )
        .select_from(SceneReview)
        .join(Inspection, SceneReview.inspection_id == Inspection.id)
        .join(User, SceneReview.reviewer_id == User.id)
        .order_by(Inspection.id, SceneReview.scene, User.username)
    )
    if inspection_ids is not None:
        q = q.where(Finding.inspection_id.in_(list(inspection_ids)))
        sq = sq.where(SceneReview.inspection_id.in_(list(inspection_ids)))
    if reviewer_id is not None:
        q = q.where(FindingReview.reviewer_id == reviewer_id)
        sq = sq.where(SceneReview.reviewer_id == reviewer_id)
    conn, streamed = s.connection(), {"yield_per": STREAM_ROWS}
    for (
        verdict,
        dscore,
        scene,
        key,
        x_m,
        clock_h,
        clock_label,
        rationale,
        description,
        mission,
        name,
        grp,
    ) in conn.execute(q, execution_options=streamed):
        group = grp or NO_GROUP
        clock = clock_label or (f"{clock_h:.1f} h" if clock_h is not None else "")
        yield StoredAnswer(
            name,
            group,
            mission,
            scene,
            "roi",
            key,
            x_m,
            clock,
            rationale,
            VERDICT_ANSWER[verdict],
            VERDICT_VALUE[verdict],
        )
        if dscore is not None:
            yield StoredAnswer(
                name,
                group,
                mission,
                scene,
                "description",
                key,
                x_m,
                clock,
                description or "",
                str(dscore),
                float(dscore),
            )
    for scene, missed, mission, name, grp in conn.execute(sq, execution_options=streamed):
        yield StoredAnswer(
            name,
            grp or NO_GROUP,
            mission,
            scene,
            "scene",
            "",
            None,
            "",
            "Were significant defects missed in this scene? (yes/no)",
            "yes" if missed else "no",
            1.0 if missed else 0.0,
        )


def metrics(answers: Iterable[StoredAnswer]) -> dict[str, Any]:
    """RAR, CC and DDS (per scene, group, reviewer, overall) of stored answers."""
    return score_answers([a.as_answer() for a in answers])


#: Running sums of one scene (revision 0004's ``review_sums``, or the same added up from the
#: reviews): ROI verdicts, agreement in halves (Confirmed 2, Partially 1), description scores
#: and their sum, scene answers, "missed" answers. A group's row names its scene
#: (group, mission, scene, *sums); a reviewer's row is (reviewer id, *sums).
SUMS = ("rois", "agreed_halves", "descriptions", "score_sum", "scene_answers", "missed")


def metrics_of(s: Session, *, inspection_ids: Sequence[int] | None = None) -> dict[str, Any]:
    """RAR, CC and DDS (per scene, group, reviewer, overall) of the stored reviews, read from
    the running sums the database keeps (revision 0004): :func:`metrics_summary` and every
    scene's row (:func:`iter_scene_scores`, sorted by group and ``mission/scene``). What the
    downloads hold; the pages show the summary and a page of scenes (:func:`scene_page`).
    The scene rows equal :func:`metrics_from_reviews`' to the last digit (the same integer
    sums through the same arithmetic); the means over scenes are float means added up by the
    database in its own order, so they may differ from it in the last digits."""
    out = metrics_summary(s, inspection_ids=inspection_ids)
    out["per_scene"] = sorted(
        (_public(x) for x in iter_scene_scores(s, inspection_ids=inspection_ids)),
        key=lambda x: (x["group"], x["scene"]),
    )
    return out


def _ratio(num: Any, den: Any, scale: int = 1) -> Any:
    """``num / (scale * den)`` in double precision, NULL where ``den`` is 0 (a score not
    defined in that scene, which AVG and COUNT then leave out). The cast matters: on
    PostgreSQL an integer over an integer is an integer."""
    return cast(num, Float) / (scale * func.nullif(den, 0))


def _scene_rar(t: Any) -> Any:
    return _ratio(t.agreed_halves, t.rois, 2)


def _scene_cc(t: Any) -> Any:
    return literal(1.0, Float) - _ratio(t.missed, t.scene_answers)


def _scene_dds(t: Any) -> Any:
    return _ratio(t.score_sum, t.descriptions)


def metrics_summary(s: Session, *, inspection_ids: Sequence[int] | None = None) -> dict[str, Any]:
    """The metrics without the per-scene rows: per group and per reviewer the means over
    their scenes, and overall the mean of the group means, averaged by the database with
    GROUP BY over the running sums (one row per group, one per reviewer come back, whatever
    the archive holds); ``scenes``: the number of (group, scene) rows."""
    g, r = ReviewGroupSums, ReviewSums
    gq = select(
        g.reviewer_group,
        func.count(),
        func.avg(_scene_rar(g)),
        func.avg(_scene_cc(g)),
        func.avg(_scene_dds(g)),
        func.count(_scene_dds(g)),
        func.sum(g.rois + g.descriptions + g.scene_answers),
    ).group_by(g.reviewer_group)
    # From the covering index ix_review_sums_reviewer_counts alone.
    rq = select(
        r.reviewer_id,
        func.count(),
        func.avg(_scene_rar(r)),
        func.avg(_scene_dds(r)),
        func.count(_scene_dds(r)),
        func.sum(r.scene_answers),
        func.sum(r.missed),
    ).group_by(r.reviewer_id)
    if inspection_ids is not None:
        ids = list(inspection_ids)
        gq, rq = gq.where(g.inspection_id.in_(ids)), rq.where(r.inspection_id.in_(ids))
    conn = s.connection()
    per_group: dict[str, dict[str, Any]] = {}
    n = 0
    for grp, scenes, rar, cc, dds, n_dds, answers in sorted(conn.execute(gq).all()):
        per_group[grp] = {
            "scenes": int(scenes),
            "rar": _float(rar),
            "cc": _float(cc),
            "dds": _float(dds),
            "dds_scenes": int(n_dds),
        }
        n += int(answers or 0)
    users = _users(s)
    per_reviewer: dict[str, dict[str, Any]] = {}
    rows = sorted(conn.execute(rq).all(), key=lambda row: users[row[0]][0])
    for rid, scenes, rar, dds, n_dds, answers, missed in rows:
        answers, missed = int(answers or 0), int(missed or 0)  # PostgreSQL: numeric sums
        per_reviewer[users[rid][0]] = {
            "group": users[rid][1],
            "scenes": int(scenes),
            "rar": _float(rar),
            # One answer per scene: the mean over scenes of 0/1 is the share of "no".
            "cc": (answers - missed) / answers if answers else None,
            "dds": _float(dds),
            "dds_scenes": int(n_dds),
        }

    def overall(key: str) -> float | None:
        vals = [v[key] for v in per_group.values() if v[key] is not None]
        return sum(vals) / len(vals) if vals else None

    return {
        "per_group": per_group,
        "per_reviewer": per_reviewer,
        "overall": {"rar": overall("rar"), "cc": overall("cc"), "dds": overall("dds")},
        "answers": n,
        "unanswered": 0,
        "scenes": sum(v["scenes"] for v in per_group.values()),
    }


def _float(v: Any) -> float | None:
    return None if v is None else float(v)


def _scene_rows(inspection_ids: Sequence[int] | None) -> Any:
    g = ReviewGroupSums
    q = select(
        g.reviewer_group,
        g.inspection_id,
        Inspection.mission_id,
        g.scene,
        *(getattr(g, c) for c in SUMS),
    ).join(Inspection, Inspection.id == g.inspection_id)
    if inspection_ids is not None:
        q = q.where(g.inspection_id.in_(list(inspection_ids)))
    return q


def _scene_score(row: Sequence[Any]) -> dict[str, Any]:
    """A (group, inspection, mission, scene, *:data:`SUMS`) row's scores, by
    :meth:`SceneSums.scores` as the reference computes them."""
    grp, iid, mission, scene, rois, halves, descs, score, answers, missed = row
    sums = SceneSums(
        agreed=halves / 2,
        rois=rois,
        missed=missed,
        scenes=answers,
        score=score,
        descriptions=descs,
    )
    out = sums.scores(grp, f"{mission}/{scene}").__dict__
    out["inspection"] = iid
    return out


def _public(x: dict[str, Any]) -> dict[str, Any]:
    """A scene row as :func:`metrics_from_reviews` gives it (without the inspection id)."""
    return {k: v for k, v in x.items() if k != "inspection"}


def iter_scene_scores(
    s: Session, *, inspection_ids: Sequence[int] | None = None
) -> Iterator[dict[str, Any]]:
    """Every (group, scene)'s scores with its ``inspection`` id, in the primary key's order
    (group, inspection, scene), fetched :data:`STREAM_ROWS` rows at a time (a download of
    every scene keeps its memory whatever the archive holds)."""
    g = ReviewGroupSums
    q = _scene_rows(inspection_ids).order_by(g.reviewer_group, g.inspection_id, g.scene)
    for row in s.connection().execute(q, execution_options={"yield_per": STREAM_ROWS}):
        yield _scene_score(row)


#: Scene rows a metrics page shows at a time (the rest: its next pages and the downloads),
#: and the most one page or API call may ask for.
SCENE_PAGE = 50
MAX_SCENE_PAGE = 1000


def scene_page(
    s: Session,
    *,
    inspection_ids: Sequence[int] | None = None,
    limit: int = SCENE_PAGE,
    offset: int = 0,
) -> list[dict[str, Any]]:
    """One page of (group, scene) scores, the newest inspections first (then by group and
    scene), each with its ``inspection`` id: a LIMIT/OFFSET read down the sums' inspection
    index, so a page costs the same whether the archive holds a hundred scenes or a million
    (plus the rows skipped by ``offset``)."""
    g = ReviewGroupSums
    q = (
        _scene_rows(inspection_ids)
        .order_by(g.inspection_id.desc(), g.reviewer_group, g.scene)
        .limit(limit)
        .offset(offset)
    )
    return [_scene_score(row) for row in s.connection().execute(q)]


def metrics_from_reviews(
    s: Session, *, inspection_ids: Sequence[int] | None = None
) -> dict[str, Any]:
    """The same as :func:`metrics_of`, added up by the database from the reviews themselves
    (the reference the running sums are tested against, and what :func:`metrics_of` computed
    before revision 0004): per (group, inspection, scene) the sums and counts whose ratios are
    the scene's scores, and per (reviewer, inspection, scene) the same for the reviewers'
    means. Equal to ``metrics(stored_answers(s, ...))`` but for the order in which a group's
    scene scores are summed (here by scene name, as the page lists them)."""
    halves = case(
        (FindingReview.verdict == "Confirmed", 2),
        (FindingReview.verdict == "Partially Confirmed", 1),
        else_=0,
    )
    missed = case((SceneReview.missed, 1), else_=0)
    group = func.coalesce(User.reviewer_group, NO_GROUP)
    fg = (
        select(
            group.label("grp"),
            Finding.inspection_id.label("iid"),
            Finding.scene.label("scene"),
            func.sum(halves).label("halves"),
            func.count().label("rois"),
            func.sum(FindingReview.description_score).label("score"),
            func.count(FindingReview.description_score).label("descs"),
        )
        .join(Finding, FindingReview.finding_id == Finding.id)
        .join(User, FindingReview.reviewer_id == User.id)
        .group_by(group, Finding.inspection_id, Finding.scene)
    )
    sg = (
        select(
            group.label("grp"),
            SceneReview.inspection_id.label("iid"),
            SceneReview.scene.label("scene"),
            func.sum(missed).label("missed"),
            func.count().label("scenes"),
        )
        .join(User, SceneReview.reviewer_id == User.id)
        .group_by(group, SceneReview.inspection_id, SceneReview.scene)
    )
    fr = (
        select(
            FindingReview.reviewer_id.label("rid"),
            Finding.inspection_id.label("iid"),
            Finding.scene.label("scene"),
            func.count().label("rois"),
            func.sum(halves).label("halves"),
            func.count(FindingReview.description_score).label("descs"),
            func.coalesce(func.sum(FindingReview.description_score), 0).label("score"),
            literal(0).label("answers"),
            literal(0).label("missed"),
        )
        .join(Finding, FindingReview.finding_id == Finding.id)
        .group_by(FindingReview.reviewer_id, Finding.inspection_id, Finding.scene)
    )
    sr = select(
        SceneReview.reviewer_id.label("rid"),
        SceneReview.inspection_id.label("iid"),
        SceneReview.scene.label("scene"),
        literal(0).label("rois"),
        literal(0).label("halves"),
        literal(0).label("descs"),
        literal(0).label("score"),
        literal(1).label("answers"),
        missed.label("missed"),
    )
    if inspection_ids is not None:
        ids = list(inspection_ids)
        fg = fg.where(Finding.inspection_id.in_(ids))
        fr = fr.where(Finding.inspection_id.in_(ids))
        sg = sg.where(SceneReview.inspection_id.in_(ids))
        sr = sr.where(SceneReview.inspection_id.in_(ids))
    fsub, ssub, both = fg.subquery(), sg.subquery(), union_all(fr, sr).subquery()
    finding_rows = s.execute(
        select(
            fsub.c.grp,
            Inspection.mission_id,
            fsub.c.scene,
            fsub.c.rois,
            fsub.c.halves,
            fsub.c.descs,
            func.coalesce(fsub.c.score, 0),
            literal(0),
            literal(0),
        ).join(Inspection, Inspection.id == fsub.c.iid)
    )
    scene_rows = s.execute(
        select(
            ssub.c.grp,
            Inspection.mission_id,
            ssub.c.scene,
            *(literal(0) for _ in range(4)),
            ssub.c.scenes,
            ssub.c.missed,
        ).join(Inspection, Inspection.id == ssub.c.iid)
    )
    by_group, n = _group_sums(
        (grp, mission, scene, *(int(v) for v in sums))  # PostgreSQL: numeric sums
        for grp, mission, scene, *sums in itertools.chain(finding_rows, scene_rows)
    )
    # Per (reviewer, inspection, scene) its sums, then as metrics_of reads them: per reviewer
    # and (ROI verdicts, description scores) the count of such scenes and their sums.
    buckets: dict[tuple[int, int, int], list[int]] = {}
    per_scene = s.execute(
        select(
            both.c.rid,
            *(func.sum(both.c[k]) for k in ("rois", "halves", "descs", "score", "answers")),
            func.sum(both.c.missed),
        ).group_by(both.c.rid, both.c.iid, both.c.scene)
    )
    for row in per_scene:
        rid, rois, agreed, descs, score, answers, miss = (int(v) for v in row)  # PG: numeric
        b = buckets.setdefault((rid, rois, descs), [0, 0, 0, 0, 0])
        for i, v in enumerate((1, agreed, score, answers, miss)):
            b[i] += v
    rows = [(*k, *v) for k, v in buckets.items()]
    return _summary(by_group, _per_reviewer(rows, _users(s)), n)


def _group_sums(
    rows: Iterable[tuple[Any, ...]],
) -> tuple[dict[tuple[str, str], SceneSums], int]:
    """Per (group, ``mission/scene``) the scene's sums from rows (group, mission, scene,
    *:data:`SUMS`; a scene may come in several rows, which add up), and the answers' count."""
    by_group: dict[tuple[str, str], SceneSums] = {}
    n = 0
    for grp, mission, scene, rois, halves, descs, score, answers, missed in rows:
        key = (grp, f"{mission}/{scene}")
        acc = by_group.get(key)
        if acc is None:
            acc = by_group[key] = SceneSums()
        # Each the float sum review-score makes of its values (1, 0.5, 0; 1-3; 1, 0): exact.
        acc.agreed += halves / 2
        acc.rois += rois
        acc.score += score
        acc.descriptions += descs
        acc.missed += missed
        acc.scenes += answers
        n += rois + descs + answers
    return by_group, n


def _users(s: Session) -> dict[int, tuple[str, str]]:
    return {
        uid: (name, grp or NO_GROUP)
        for uid, name, grp in s.execute(select(User.id, User.username, User.reviewer_group))
    }


def _exact_mean(total: Fraction, count: int) -> float | None:
    return float(total / count) if count else None


def _per_reviewer(
    buckets: Iterable[Sequence[int]], users: dict[int, tuple[str, str]]
) -> dict[str, dict[str, Any]]:
    """Per reviewer the means over their scenes (``review-score``'s ``reviewer_row``) from
    buckets (reviewer id, ROI verdicts, description scores, number of such scenes, and their
    sums of agreement halves, scores, scene answers, "missed"): a reviewer's RAR is the mean
    over their scenes of agreed/verdicts, which is, scenes of equal verdict count taken
    together, sum(halves / (2 * verdicts)) / scenes, and so for DDS. Added up as exact
    fractions and rounded once, so the mean does not depend on the order of the scenes (a
    float sum would, in its last digits)."""
    by: dict[int, list[Any]] = {}
    for rid, rois, descs, count, halves, score, answers, missed in buckets:
        # scenes, RAR sum and scenes, DDS sum and scenes, scene answers, "missed" answers
        m = by.setdefault(rid, [0, Fraction(0), 0, Fraction(0), 0, 0, 0])
        m[0] += count
        if rois:
            m[1] += Fraction(int(halves), 2 * int(rois))
            m[2] += count
        if descs:
            m[3] += Fraction(int(score), int(descs))
            m[4] += count
        m[5] += int(answers)
        m[6] += int(missed)
    out = {}
    for rid, (scenes, rar, n_rar, dds, n_dds, answers, missed) in sorted(
        by.items(), key=lambda kv: users[kv[0]][0]
    ):
        out[users[rid][0]] = {
            "group": users[rid][1],
            "scenes": int(scenes),
            "rar": _exact_mean(rar, n_rar),
            "cc": _exact_mean(Fraction(answers - missed), answers),
            "dds": _exact_mean(dds, n_dds),
            "dds_scenes": int(n_dds),
        }
    return out


def _summary(
    by_group: dict[tuple[str, str], SceneSums], per_reviewer: dict[str, Any], n: int
) -> dict[str, Any]:
    per_scene = [by_group[k].scores(*k) for k in sorted(by_group)]
    return summarise(per_scene, per_reviewer, n)


def review_state(s: Session) -> tuple[Any, ...]:
    """A fingerprint of the review metrics: the version the database counts up on every
    change of the running sums (revision 0006: any review added, changed or deleted, by any
    path, a cascade, a reviewer changing group) and the users' names and groups (the
    per-reviewer rows are named by them). One primary-key lookup and a read of the (few)
    users, whatever the archive holds."""
    version = s.scalar(select(ReviewMetricsVersion.version).where(ReviewMetricsVersion.id == 1))
    users = s.execute(select(User.id, User.username, User.reviewer_group).order_by(User.id))
    return (version, *users)


class MetricsCache:
    """The metrics summary (:func:`metrics_summary`, no per-scene rows) of each scope (all,
    an inspection's, a culvert's), kept until a review changes (:func:`review_state`):
    averaging the running sums of a large archive takes tens of milliseconds, the fingerprint
    less than one. Read it in a transaction that only reads (as the pages do): metrics seen
    inside a writer's transaction that then rolls back would carry a version that a later
    change reuses. Bounded; one per app."""

    def __init__(self, size: int = 64) -> None:
        from culvert_vision.archive.cache import StateCache

        self._cache: StateCache[dict[str, Any]] = StateCache(size)

    def get(self, s: Session, scope: Any, inspection_ids: Sequence[int] | None) -> dict[str, Any]:
        """The metrics summary of ``scope``: a shallow copy (replace its keys, do not change
        its values in place)."""
        out = self._cache.get(
            scope, review_state(s), lambda: metrics_summary(s, inspection_ids=inspection_ids)
        )
        return dict(out)


def sheet_csv(answers: Iterable[StoredAnswer]) -> str:
    """Stored answers as a review sheet (``review-score`` reads it back to the same scores)."""
    return "".join(sheet_csv_chunks(answers))


#: A cell starting with one of these is a formula to a spreadsheet (``_csv_safe`` decides).
_FORMULA_START = frozenset("=+-@\t\r")


def _cell(v: str) -> str:
    # The common case (a cell that cannot be a formula) without the call.
    return _csv_safe(v) if v[:1] in _FORMULA_START else v


def sheet_csv_chunks(
    answers: Iterable[StoredAnswer], rows_per_chunk: int = STREAM_ROWS
) -> Iterator[str]:
    """:func:`sheet_csv` in pieces of ``rows_per_chunk`` rows (the header with the first), for
    a download that streams: a cell that a spreadsheet would run as a formula (= + - @ first)
    is neutralised with a leading quote, as ``report.findings`` does for its CSV."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(SHEET_COLUMNS)
    n = 0
    for a in answers:
        w.writerow(
            (
                _cell(a.reviewer),
                _cell(a.group),
                _cell(a.mission),
                _cell(a.scene),
                a.item,
                _cell(a.roi_id),
                "" if a.x_m is None else _cell(f"{a.x_m:.2f}"),
                _cell(a.clock),
                _cell(a.text),
                _cell(a.answer),
            )
        )
        n += 1
        if n % rows_per_chunk == 0:
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
    if buf.tell() or n == 0:
        yield buf.getvalue()
