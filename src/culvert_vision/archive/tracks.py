"""Defect tracks across a culvert's inspections, kept in the database and updated one
inspection at a time with the matching of :mod:`culvert_vision.report.history`
(:func:`~culvert_vision.report.history.advance_tracks`), not a copy of it.

Importing inspection N+1 loads the tracks as they stood after inspection N (their latest seen
patch in the culvert's reference x, and their entries), steps them with N+1's findings and
images, and writes the new entries: the earlier inspections are not read again. An inspection
imported out of time order (an older run found later) rewinds the tracks to before it and
steps again through it and the later ones, from what the database holds.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session, selectinload

from culvert_vision.archive import models as m
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.wallpatch import WallPatch
from culvert_vision.report import history as h
from culvert_vision.report.findings import Finding


def entry_from_json(d: dict[str, Any]) -> h.TrackEntry:
    """Inverse of :meth:`report.history.TrackEntry.to_json`."""
    lc = d.get("label_change")
    size = d.get("size_m")
    ext = d.get("extent_ratio")
    return h.TrackEntry(
        run=int(d["run"]),
        status=str(d["status"]),
        finding_id=d.get("finding_id"),
        also=list(d.get("also") or []),
        label=d.get("label"),
        kind=d.get("kind"),
        description=d.get("description"),
        x_m=d.get("x_m"),
        x_ref_m=d.get("x_ref_m"),
        clock=d.get("clock"),
        clock_label=d.get("clock_label"),
        area_m2=d.get("area_m2"),
        size_m=(float(size[0]), float(size[1])) if size else None,
        area_ratio=d.get("area_ratio"),
        extent_ratio=(ext[0], ext[1]) if ext else None,
        iou_with_previous=d.get("iou_with_previous"),
        label_change=(lc["from"], lc["to"]) if lc else None,
        coverage=d.get("coverage"),
        covered_by=d.get("covered_by"),
    )


def _camera(spec: dict[str, Any] | None) -> PinholeCamera | None:
    if not spec:
        return None
    return PinholeCamera.from_mapping(spec)


def camera_json(cam: PinholeCamera) -> dict[str, Any]:
    return {
        "width": int(cam.width),
        "height": int(cam.height),
        "fx": float(cam.fx),
        "fy": float(cam.fy),
        "cx": float(cam.cx),
        "cy": float(cam.cy),
    }


def run_record(insp: m.Inspection) -> h.RunRecord:
    """The tracking's view of a stored inspection: findings, culvert circle and the images
    that looked at the wall (frames a proposer answered on, close-ups), with their poses."""
    views: list[h.View] = []
    for fr in insp.frames:
        cam = _camera(fr.camera)
        if fr.answered and fr.T_S_C is not None and cam is not None:
            views.append(h.View("frame", fr.path, np.asarray(fr.T_S_C, dtype=np.float64), cam))
    for c in insp.closeups:
        cam = _camera(c.camera)
        if c.T_S_C is not None and cam is not None:
            views.append(h.View("closeup", c.path, np.asarray(c.T_S_C, dtype=np.float64), cam))
    return h.RunRecord(
        name=insp.mission_id,
        findings=[Finding.model_validate(f.data) for f in insp.findings],
        circle=CulvertCircle(insp.radius_m, insp.center_y_m, insp.center_z_m),
        views=views,
        started=insp.started_at,
        scene=insp.scene,
        path=insp.run_name,
    )


def load_tracks(session: Session, culvert_id: str, before_seq: int) -> list[h.Track]:
    """The culvert's tracks as they stood after inspection ``before_seq - 1``, in creation
    order (the order :func:`report.history.advance_tracks` keeps)."""
    rows = session.scalars(
        select(m.Track)
        .where(m.Track.culvert_id == culvert_id, m.Track.first_seq < before_seq)
        .order_by(m.Track.first_seq, m.Track.id)
        .options(selectinload(m.Track.entries))
    ).all()
    out: list[h.Track] = []
    for row in rows:
        entries = [e for e in row.entries if e.seq < before_seq]
        seen = [e for e in entries if e.status in h.SEEN_STATUSES]
        if not seen:  # cannot happen: a track starts with a seen entry
            continue
        last = seen[-1]
        assert last.x_min_m is not None and last.x_max_m is not None
        assert last.angle_start_rad is not None and last.angle_end_rad is not None
        patch = WallPatch(last.x_min_m, last.x_max_m, last.angle_start_rad, last.angle_end_rad)
        t = h.Track(row.track_key, patch, row.first_seq)
        t.entries = [entry_from_json(e.data) for e in entries]
        out.append(t)
    return out


def _finite(v: float | None) -> float | None:
    return v if v is not None and math.isfinite(v) else None


def _write_step(
    session: Session,
    culvert_id: str,
    insp: m.Inspection,
    tracks: list[h.Track],
    finding_ids: dict[str, int],
) -> None:
    """Store the entries the step appended (and the tracks it created) for ``insp``."""
    existing = {
        t.track_key: t
        for t in session.scalars(select(m.Track).where(m.Track.culvert_id == culvert_id))
    }
    for t in tracks:
        e = t.entries[-1]
        row = existing.get(t.id)
        if row is None:
            row = m.Track(
                culvert_id=culvert_id,
                track_key=t.id,
                first_seq=t.first_run,
                status=e.status,
                x_min_m=t.patch.x_min,
                x_max_m=t.patch.x_max,
                angle_start_rad=t.patch.a_start,
                angle_end_rad=t.patch.a_end,
            )
            session.add(row)
        seen = e.status in h.SEEN_STATUSES
        p = t.patch if seen else None
        doc = t.to_json()
        row.status = e.status
        row.last_seen_seq = doc["last_seen_run"]
        row.kind, row.label, row.clock = doc["kind"], doc["label"], doc["clock"]
        row.x_min_m, row.x_max_m = t.patch.x_min, t.patch.x_max
        row.angle_start_rad, row.angle_end_rad = t.patch.a_start, t.patch.a_end
        row.ever_confirmed = bool(doc["ever_confirmed"])
        row.area_growth_since_first = _finite(doc["area_growth_since_first"])
        session.add(
            m.TrackEntry(
                track=row,
                inspection_id=insp.id,
                seq=e.run,
                status=e.status,
                finding_id=finding_ids.get(e.finding_id) if e.finding_id else None,
                label=e.label,
                kind=e.kind,
                x_ref_m=e.x_ref_m,
                clock=e.clock,
                x_min_m=p.x_min if p else None,
                x_max_m=p.x_max if p else None,
                angle_start_rad=p.a_start if p else None,
                angle_end_rad=p.a_end if p else None,
                area_m2=e.area_m2,
                area_ratio=_finite(e.area_ratio),
                coverage=e.coverage,
                data=e.to_json(),
            )
        )


def step_inspection(
    session: Session,
    insp: m.Inspection,
    tracks: list[h.Track],
    config: h.HistoryConfig | None = None,
) -> list[str]:
    """Advance ``tracks`` (the state after the culvert's previous inspection) by ``insp`` and
    store the result; returns the step's notes."""
    step = h.advance_tracks(tracks, run_record(insp), insp.seq, config)
    finding_ids = {f.finding_key: f.id for f in insp.findings}
    _write_step(session, insp.culvert_id, insp, tracks, finding_ids)
    insp.offset_m = step.offset.offset_m
    insp.offset = step.offset.to_json()
    counts = Counter(t.entries[-1].status for t in tracks)
    insp.track_counts = {s: counts.get(s, 0) for s in h.STATUSES}
    notes = list(step.notes)
    if step.unplaced:
        notes.append(f"not placed on the wall, so not tracked: {', '.join(step.unplaced)}")
    return notes


def update_tracks(
    session: Session, insp: m.Inspection, config: h.HistoryConfig | None = None
) -> list[str]:
    """Bring the culvert's tracks up to date after ``insp`` was added at position
    ``insp.seq``: one step when it is the latest inspection; otherwise rewind to before it and
    step through it and every later inspection. Returns notes (also stored on inspections)."""
    later = session.scalars(
        select(m.Inspection)
        .where(m.Inspection.culvert_id == insp.culvert_id, m.Inspection.seq > insp.seq)
        .order_by(m.Inspection.seq)
    ).all()
    notes: list[str] = []
    if later:
        # Out of time order: drop what the later inspections contributed and step again.
        session.execute(
            delete(m.TrackEntry).where(
                m.TrackEntry.track_id.in_(
                    select(m.Track.id).where(m.Track.culvert_id == insp.culvert_id)
                ),
                m.TrackEntry.seq >= insp.seq,
            )
        )
        session.execute(
            delete(m.Track).where(
                m.Track.culvert_id == insp.culvert_id, m.Track.first_seq >= insp.seq
            )
        )
        session.flush()
        session.expire_all()
        notes.append(
            f"imported before {len(later)} later inspection(s) of this culvert: their tracks "
            "were recomputed from this one on"
        )
    tracks = load_tracks(session, insp.culvert_id, insp.seq)
    for step_insp in [insp, *later]:
        step_notes = step_inspection(session, step_insp, tracks, config)
        session.flush()
        if step_insp is insp:
            notes.extend(step_notes)
    return notes
