"""Reviews stored in the archive, and the paper's RAR, CC and DDS computed from them with the
``review-score`` maths (:func:`culvert_vision.report.review.score_answers`).

A reviewer's verdict on a finding answers the sheet's ``roi`` question (Confirmed 1, Partially
Confirmed 0.5, Not Confirmed 0: agreement with the VLM's reasoning), its 1-3 description score
the ``description`` question, and "significant defects missed?" per scene the ``scene``
question. Scenes are keyed ``mission/scene`` as in the sheets, so inspections never collide.
Reviewers without a group are scored as the group ``ungrouped``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.models import (
    VERDICTS,
    Finding,
    FindingReview,
    Inspection,
    SceneReview,
    User,
)
from culvert_vision.report.findings import _csv_safe
from culvert_vision.report.review import (
    SHEET_COLUMNS,
    Answer,
    SceneSums,
    reviewer_row,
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
MAX_COMMENT = 4000


class Forbidden(ArchiveError):
    """The signed-in user may not do this (answered with 403)."""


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


def save_finding_review(
    s: Session,
    user: User,
    finding_id: int,
    verdict: str,
    description_score: Any = None,
    comment: Any = "",
) -> FindingReview:
    """Create or change ``user``'s own review of a finding."""
    if not can_review(user):
        raise Forbidden(f"{user.role}s do not review; a reviewer or admin account does")
    if s.get(Finding, finding_id) is None:
        raise ArchiveError(f"no finding with id {finding_id}")
    row = s.scalar(
        select(FindingReview).where(
            FindingReview.reviewer_id == user.id, FindingReview.finding_id == finding_id
        )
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
    """A finding review the user may change: only its author's (403 for anyone else)."""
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
    q = (
        select(FindingReview, Finding, Inspection.mission_id, User)
        .join(Finding, FindingReview.finding_id == Finding.id)
        .join(Inspection, Finding.inspection_id == Inspection.id)
        .join(User, FindingReview.reviewer_id == User.id)
        .order_by(Inspection.id, Finding.scene, Finding.x_m, Finding.finding_key, User.username)
    )
    sq = (
        select(SceneReview, Inspection.mission_id, User)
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
    out: list[StoredAnswer] = []
    for r, f, mission, u in s.execute(q).all():
        group = u.reviewer_group or NO_GROUP
        clock = f.clock_label or (f"{f.clock:.1f} h" if f.clock is not None else "")
        out.append(
            StoredAnswer(
                u.username,
                group,
                mission,
                f.scene,
                "roi",
                f.finding_key,
                f.x_m,
                clock,
                f.rationale,
                VERDICT_ANSWER[r.verdict],
                VERDICT_VALUE[r.verdict],
            )
        )
        if r.description_score is not None:
            out.append(
                StoredAnswer(
                    u.username,
                    group,
                    mission,
                    f.scene,
                    "description",
                    f.finding_key,
                    f.x_m,
                    clock,
                    f.description or "",
                    str(r.description_score),
                    float(r.description_score),
                )
            )
    for sr, mission, u in s.execute(sq).all():
        out.append(
            StoredAnswer(
                u.username,
                u.reviewer_group or NO_GROUP,
                mission,
                sr.scene,
                "scene",
                "",
                None,
                "",
                "Were significant defects missed in this scene? (yes/no)",
                "yes" if sr.missed else "no",
                1.0 if sr.missed else 0.0,
            )
        )
    return out


def metrics(answers: Iterable[StoredAnswer]) -> dict[str, Any]:
    """RAR, CC and DDS (per scene, group, reviewer, overall) of stored answers."""
    return score_answers([a.as_answer() for a in answers])


def metrics_of(s: Session, *, inspection_ids: Sequence[int] | None = None) -> dict[str, Any]:
    """The same as ``metrics(stored_answers(s, ...))``, with the per-scene sums and counts
    added up by the database (GROUP BY group or reviewer, inspection, scene): a page over
    tens of thousands of reviews reads a few hundred rows, not every review."""
    group = func.coalesce(User.reviewer_group, NO_GROUP)
    value = case(*((FindingReview.verdict == v, x) for v, x in VERDICT_VALUE.items()), else_=0.0)
    by_group: dict[tuple[str, str], SceneSums] = {}
    by_reviewer: dict[str, tuple[str, dict[str, SceneSums]]] = {}
    n = 0

    def sums(who: Any, key: Any) -> SceneSums:
        return by_group.setdefault((who, key), SceneSums())

    def rsums(name: str, grp: str, key: str) -> SceneSums:
        return by_reviewer.setdefault(name, (grp, {}))[1].setdefault(key, SceneSums())

    fq = (
        select(
            User.username,
            group,
            Inspection.mission_id,
            Finding.scene,
            func.sum(value),
            func.count(),
            func.sum(FindingReview.description_score),
            func.count(FindingReview.description_score),
        )
        .join(Finding, FindingReview.finding_id == Finding.id)
        .join(Inspection, Finding.inspection_id == Inspection.id)
        .join(User, FindingReview.reviewer_id == User.id)
        .group_by(User.username, group, Inspection.mission_id, Finding.scene)
        .order_by(Inspection.mission_id, Finding.scene, User.username)
    )
    sq = (
        select(
            User.username,
            group,
            Inspection.mission_id,
            SceneReview.scene,
            func.sum(case((SceneReview.missed, 1.0), else_=0.0)),
            func.count(),
        )
        .join(Inspection, SceneReview.inspection_id == Inspection.id)
        .join(User, SceneReview.reviewer_id == User.id)
        .group_by(User.username, group, Inspection.mission_id, SceneReview.scene)
        .order_by(Inspection.mission_id, SceneReview.scene, User.username)
    )
    if inspection_ids is not None:
        fq = fq.where(Finding.inspection_id.in_(list(inspection_ids)))
        sq = sq.where(SceneReview.inspection_id.in_(list(inspection_ids)))
    for name, grp, mission, scene, agreed, rois, score, descs in s.execute(fq).all():
        key = f"{mission}/{scene}"
        for acc in (sums(grp, key), rsums(name, grp, key)):
            acc.agreed += float(agreed or 0.0)
            acc.rois += int(rois)
            acc.score += float(score or 0.0)
            acc.descriptions += int(descs)
        n += int(rois) + int(descs)
    for name, grp, mission, scene, missed, count in s.execute(sq).all():
        key = f"{mission}/{scene}"
        for acc in (sums(grp, key), rsums(name, grp, key)):
            acc.missed += float(missed or 0.0)
            acc.scenes += int(count)
        n += int(count)
    per_scene = [acc.scores(g, key) for (g, key), acc in sorted(by_group.items())]
    per_reviewer = {
        name: reviewer_row([grp], [acc.scores("_", key) for key, acc in scenes.items()])
        for name, (grp, scenes) in sorted(by_reviewer.items())
    }
    return summarise(per_scene, per_reviewer, n)


def review_state(s: Session) -> tuple[Any, ...]:
    """A fingerprint of every stored review (counts, last ids, last changes): it changes
    whenever a review is added, changed or deleted, and costs two index lookups."""
    out: list[Any] = []
    for t in (FindingReview, SceneReview):
        out.extend(s.execute(select(func.count(), func.max(t.id), func.max(t.updated_at))).one())
    return tuple(out)


class MetricsCache:
    """The metrics of each scope (all, an inspection's, a culvert's), kept until a review
    changes (:func:`review_state`): summing every review of a large archive takes seconds,
    reading the fingerprint a millisecond. Bounded; one per app."""

    def __init__(self, size: int = 64) -> None:
        import threading

        self.size = size
        self._data: dict[Any, tuple[tuple[Any, ...], dict[str, Any]]] = {}
        self._lock = threading.Lock()

    def get(self, s: Session, scope: Any, inspection_ids: Sequence[int] | None) -> dict[str, Any]:
        """The metrics of ``scope``: a shallow copy (replace its keys, do not change its
        values in place)."""
        state = review_state(s)
        with self._lock:
            hit = self._data.get(scope)
        if hit is not None and hit[0] == state:
            return dict(hit[1])
        out = metrics_of(s, inspection_ids=inspection_ids)
        with self._lock:
            if len(self._data) >= self.size:
                self._data.pop(next(iter(self._data)))
            self._data[scope] = (state, out)
        return dict(out)


def sheet_csv(answers: Iterable[StoredAnswer]) -> str:
    """Stored answers as a review sheet (``review-score`` reads it back to the same scores)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(SHEET_COLUMNS))
    w.writeheader()
    for a in answers:
        row = {
            "reviewer": a.reviewer,
            "group": a.group,
            "mission": a.mission,
            "scene": a.scene,
            "item": a.item,
            "roi_id": a.roi_id,
            "x_m": "" if a.x_m is None else f"{a.x_m:.2f}",
            "clock": a.clock,
            "text": a.text,
            "answer": a.answer,
        }
        w.writerow({k: _csv_safe(v) for k, v in row.items()})
    return buf.getvalue()
