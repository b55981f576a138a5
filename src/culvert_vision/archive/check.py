"""``culvert-vision archive check``: is the archive whole and consistent?

What an owner (and a restore, and the fault tests) asks of an archive, each checked apart so a
problem is named where it is:

- **inspections complete**: every inspection holds the findings, frames and close-ups its row
  counts, every file it lists has its blob row, and its culvert exists (an import is one
  transaction, so a half inspection means the database itself was damaged);
- **blobs**: every blob a committed inspection lists is in the store and reads back as its
  sha256 says (``gc``'s rule: raw and gzip blobs by their bytes, re-encoded images by their
  decoded pixels); a blob row no inspection lists is reported as a note, not a problem (``gc``
  removes it after its grace period);
- **running sums**: the review metrics' running sums (revision 0004's ``review_sums`` and
  ``review_group_sums``, kept by triggers) equal a recount from the stored reviews;
- **tracks**: every track entry belongs to an inspection of the track's culvert, at that
  inspection's sequence number, and its finding (if any) to that inspection.

Reads only, in one read-only pass (on SQLite a deferred transaction that takes no write lock).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from culvert_vision.archive import models as m
from culvert_vision.archive.gc import _referenced, blob_problem
from culvert_vision.archive.importer import read_committed
from culvert_vision.archive.store import BlobStore

if TYPE_CHECKING:
    from culvert_vision.archive.db import Archive

#: The sums' columns (revision 0004), and a verdict's weight in ``agreed_halves``.
SUM_COLUMNS = ("rois", "agreed_halves", "descriptions", "score_sum", "scene_answers", "missed")
HALVES = {"Confirmed": 2, "Partially Confirmed": 1, "Not Confirmed": 0}
NO_GROUP = "ungrouped"
#: problems listed per check before the rest is counted
MAX_LISTED = 20


@dataclass
class CheckReport:
    """What ``archive check`` found. ``problems`` maps a check's name to what is wrong there
    (empty lists: that check passed); ``counts`` says how much was looked at."""

    problems: dict[str, list[str]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not any(self.problems.values())

    def add(self, check: str, problems: list[str]) -> None:
        extra = len(problems) - MAX_LISTED
        listed = problems[:MAX_LISTED] + ([f"... and {extra} more"] if extra > 0 else [])
        self.problems[check] = listed

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "problems": self.problems,
            "counts": self.counts,
            "notes": self.notes,
        }


def check_archive(archive: Archive, *, blobs: bool = True) -> CheckReport:
    """Every check of the module docstring (``blobs=False`` skips reading the blobs back,
    which reads the whole store)."""
    rep = CheckReport()
    with archive.sessions() as outer, read_committed(outer) as s:
        session = s if s is not None else outer
        rep.add("inspections", _check_inspections(session, rep))
        rep.add("blobs", _check_blobs(session, BlobStore(archive.store_root), rep, read=blobs))
        rep.add("running sums", _check_sums(session, rep))
        rep.add("tracks", _check_tracks(session, rep))
    return rep


def _count_by_inspection(s: Session, model: Any) -> dict[int, int]:
    rows = s.execute(select(model.inspection_id, func.count()).group_by(model.inspection_id))
    return {int(i): int(n) for i, n in rows}


def _check_inspections(s: Session, rep: CheckReport) -> list[str]:
    out: list[str] = []
    culverts = set(s.scalars(select(m.Culvert.id)))
    findings = _count_by_inspection(s, m.Finding)
    frames = _count_by_inspection(s, m.Frame)
    closeups = _count_by_inspection(s, m.Closeup)
    n = 0
    for ins in s.scalars(select(m.Inspection).order_by(m.Inspection.id)):
        n += 1
        name = f"inspection {ins.id} ({ins.mission_id})"
        if ins.culvert_id not in culverts:
            out.append(f"{name}: its culvert {ins.culvert_id!r} is not registered")
        for what, have, want in (
            ("findings", findings.get(ins.id, 0), ins.n_findings),
            ("frames", frames.get(ins.id, 0), ins.n_frames),
            ("close-ups", closeups.get(ins.id, 0), ins.n_closeups),
        ):
            if have != want:
                out.append(f"{name}: holds {have} {what}, its record says {want} (half imported)")
    unlisted = s.execute(
        select(m.InspectionFile.inspection_id, m.InspectionFile.path)
        .outerjoin(m.Blob, m.Blob.sha256 == m.InspectionFile.sha256)
        .where(m.Blob.sha256.is_(None))
    ).all()
    out += [f"inspection {i}: file {p} has no blob row" for i, p in unlisted]
    rep.counts["inspections"] = n
    return out


def _check_blobs(s: Session, store: BlobStore, rep: CheckReport, *, read: bool) -> list[str]:
    out: list[str] = []
    referenced = _referenced(s)
    rows = {b.sha256: b for b in s.scalars(select(m.Blob))}
    missing_rows = sorted(referenced - set(rows))
    out += [f"blob {sha} is listed by an inspection but has no row" for sha in missing_rows]
    spare = len(set(rows) - referenced)
    if spare:
        rep.notes.append(f"{spare} blob row(s) no inspection lists (`archive gc` removes them)")
    checked = 0
    for sha in sorted(referenced & set(rows)):
        b = rows[sha]
        if read:
            why = blob_problem(store, b)
            checked += 1
        else:
            why = None if store.path_of(b.stored_path).is_file() else "missing"
        if why is not None:
            out.append(f"{b.stored_path}: {why}")
    rep.counts["blobs"] = len(referenced)
    rep.counts["blobs_read"] = checked
    return out


def recount_sums(s: Session) -> tuple[Counter[tuple[Any, ...]], Counter[tuple[Any, ...]]]:
    """The running sums as the stored reviews add up: per (reviewer, inspection, scene,
    column) and per (group, inspection, scene, column); zero entries left out."""
    per: Counter[tuple[Any, ...]] = Counter()
    reviews = select(
        m.FindingReview.reviewer_id,
        m.Finding.inspection_id,
        m.Finding.scene,
        m.FindingReview.verdict,
        m.FindingReview.description_score,
    ).join(m.Finding, m.Finding.id == m.FindingReview.finding_id)
    for rid, iid, scene, verdict, score in s.execute(reviews):
        key = (rid, iid, scene)
        per[(*key, "rois")] += 1
        per[(*key, "agreed_halves")] += HALVES.get(verdict, 0)
        per[(*key, "descriptions")] += int(score is not None)
        per[(*key, "score_sum")] += int(score or 0)
    scenes = select(
        m.SceneReview.reviewer_id,
        m.SceneReview.inspection_id,
        m.SceneReview.scene,
        m.SceneReview.missed,
    )
    for rid, iid, scene, missed in s.execute(scenes):
        per[(rid, iid, scene, "scene_answers")] += 1
        per[(rid, iid, scene, "missed")] += int(bool(missed))
    group = {u.id: u.reviewer_group or NO_GROUP for u in s.scalars(select(m.User))}
    by_group: Counter[tuple[Any, ...]] = Counter()
    for (rid, iid, scene, col), v in per.items():
        by_group[(group.get(rid, NO_GROUP), iid, scene, col)] += v
    return +per, +by_group


def _stored_sums(s: Session, table: Any, key_column: str) -> Counter[tuple[Any, ...]]:
    out: Counter[tuple[Any, ...]] = Counter()
    for r in s.scalars(select(table)):
        key = (getattr(r, key_column), r.inspection_id, r.scene)
        for col in SUM_COLUMNS:
            out[(*key, col)] += int(getattr(r, col) or 0)
    return +out


def _sum_differences(
    name: str, stored: Counter[tuple[Any, ...]], recount: Counter[tuple[Any, ...]]
) -> list[str]:
    out = []
    for key in sorted(set(stored) | set(recount), key=str):
        if stored[key] != recount[key]:
            who, iid, scene, col = key
            out.append(
                f"{name} {who!r}, inspection {iid}, scene {scene!r}: {col} is {stored[key]}, "
                f"the reviews add up to {recount[key]}"
            )
    return out


def _check_sums(s: Session, rep: CheckReport) -> list[str]:
    per, by_group = recount_sums(s)
    rep.counts["reviews"] = int(s.scalar(select(func.count()).select_from(m.FindingReview)) or 0)
    out = _sum_differences("reviewer", _stored_sums(s, m.ReviewSums, "reviewer_id"), per)
    out += _sum_differences("group", _stored_sums(s, m.ReviewGroupSums, "reviewer_group"), by_group)
    if out:
        out.append(
            "the sums are kept by the database's triggers: a difference means they were "
            "bypassed or damaged; `archive upgrade` after a downgrade to 0003 rebuilds them"
        )
    return out


def _check_tracks(s: Session, rep: CheckReport) -> list[str]:
    out: list[str] = []
    ins = {i.id: (i.culvert_id, i.seq) for i in s.scalars(select(m.Inspection))}
    finding_ins = {
        int(f): int(i) for f, i in s.execute(select(m.Finding.id, m.Finding.inspection_id))
    }
    tracks = {t.id: t for t in s.scalars(select(m.Track))}
    n = 0
    for e in s.scalars(select(m.TrackEntry).order_by(m.TrackEntry.id)):
        n += 1
        t = tracks.get(e.track_id)
        where = f"track {e.track_id} entry {e.id}"
        if t is None or e.inspection_id not in ins:
            out.append(f"{where}: its track or inspection is gone")
            continue
        culvert, seq = ins[e.inspection_id]
        if culvert != t.culvert_id:
            out.append(f"{where}: inspection {e.inspection_id} is of culvert {culvert!r}")
        if e.seq != seq:
            out.append(f"{where}: seq {e.seq}, its inspection is number {seq}")
        if e.finding_id is not None and finding_ins.get(e.finding_id) != e.inspection_id:
            out.append(f"{where}: finding {e.finding_id} is not of inspection {e.inspection_id}")
    rep.counts["tracks"] = len(tracks)
    rep.counts["track_entries"] = n
    return out
