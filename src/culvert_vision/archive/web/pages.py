"""What the archive's pages and its JSON API show, read from the database: one function per
page, returning plain data (dicts and lists) that the API sends as JSON and the templates
render, so the two never disagree. Queries go through the ORM (parameterised)."""

from __future__ import annotations

import math
from collections import defaultdict
from datetime import datetime
from typing import Any

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session, defer, selectinload

from culvert_vision.archive.cache import StateCache
from culvert_vision.archive.errors import NotFound
from culvert_vision.archive.models import (
    Culvert,
    FindingReview,
    Frame,
    Inspection,
    SceneReview,
    Track,
    TrackEntry,
    User,
)
from culvert_vision.archive.models import Finding as FindingRow
from culvert_vision.report.findings import LABELS
from culvert_vision.report.history_html import STATUS_HEX
from culvert_vision.report.wallmap import MapItem, wall_map_svg

#: Track statuses in the order the condition trend lists them.
TREND_STATUSES = ("new", "grown", "persisting", "reappeared", "shrunk", "resolved")


#: Loader options for inspections that only :func:`inspection_summary` reads: the runs' JSON
#: documents (mission with its rig, summary, notes, offset) are left unread.
SUMMARY_ONLY = tuple(
    defer(c) for c in (Inspection.mission, Inspection.summary, Inspection.notes, Inspection.offset)
)


def _iso(t: datetime | None) -> str | None:
    return t.isoformat() if t else None


def _finite(v: float | None) -> float | None:
    return v if v is not None and math.isfinite(v) else None


def label_counts(s: Session, inspection_ids: list[int]) -> dict[int, dict[str, int]]:
    """Per inspection: findings per assessment label ('not assessed' for none)."""
    out: dict[int, dict[str, int]] = defaultdict(dict)
    if not inspection_ids:
        return out
    q = (
        select(FindingRow.inspection_id, FindingRow.label, func.count())
        .where(FindingRow.inspection_id.in_(inspection_ids))
        .group_by(FindingRow.inspection_id, FindingRow.label)
    )
    for iid, label, n in s.execute(q).all():
        out[iid][label or "not assessed"] = int(n)
    return out


def inspection_summary(insp: Inspection, labels: dict[str, int]) -> dict[str, Any]:
    return {
        "id": insp.id,
        "culvert_id": insp.culvert_id,
        "seq": insp.seq,
        "mission_id": insp.mission_id,
        "run_name": insp.run_name,
        "started_at": _iso(insp.started_at),
        "imported_at": _iso(insp.imported_at),
        "status": insp.status,
        "length_covered_m": _finite(insp.length_covered_m),
        "offset_m": insp.offset_m,
        "n_findings": insp.n_findings,
        "n_frames": insp.n_frames,
        "n_closeups": insp.n_closeups,
        "labels": {lab: labels.get(lab, 0) for lab in (*LABELS, "not assessed")},
        "track_counts": dict(insp.track_counts or {}),
    }


def culvert_summary(c: Culvert) -> dict[str, Any]:
    return {
        "id": c.id,
        "name": c.name,
        "owner": c.owner,
        "asset_id": c.asset_id,
        "description": c.description,
        "length_m": c.length_m,
        "diameter_m": c.diameter_m,
        "inlet": [c.inlet_lat_deg, c.inlet_lon_deg],
        "outlet": [c.outlet_lat_deg, c.outlet_lon_deg],
        "azimuth_deg": c.azimuth_deg,
        "sections": [
            {"x_start_m": x.x_start_m, "x_end_m": x.x_end_m, "material": x.material}
            for x in c.sections
        ],
    }


def _culvert_filter(q: str | None) -> Any:
    """Culverts whose id, name, asset id or owner contains ``q`` (case-insensitive; a bound
    parameter, with LIKE's wildcards escaped)."""
    if not q:
        return None
    pat = (
        "%" + q.strip().lower().replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
    )
    cols = (Culvert.id, Culvert.name, Culvert.asset_id, Culvert.owner)
    return or_(*(func.lower(c).like(pat, escape="\\") for c in cols))


def count_culverts(s: Session, q: str | None = None) -> int:
    query = select(func.count()).select_from(Culvert)
    if (cond := _culvert_filter(q)) is not None:
        query = query.where(cond)
    return int(s.scalar(query) or 0)


def culverts_page(
    s: Session, *, q: str | None = None, offset: int = 0, limit: int | None = None
) -> list[dict[str, Any]]:
    """Culverts (by id; those matching ``q``, ``limit`` from ``offset``) with their number
    of inspections and their latest one's condition."""
    query = select(Culvert).order_by(Culvert.id).offset(offset)
    if (cond := _culvert_filter(q)) is not None:
        query = query.where(cond)
    if limit is not None:
        query = query.limit(limit)
    culverts = s.scalars(query).all()
    ids = [c.id for c in culverts]
    counts = dict(
        s.execute(
            select(Inspection.culvert_id, func.count())
            .where(Inspection.culvert_id.in_(ids))
            .group_by(Inspection.culvert_id)
        ).all()
    )
    latest_seq = (
        select(Inspection.culvert_id, func.max(Inspection.seq).label("seq"))
        .where(Inspection.culvert_id.in_(ids))
        .group_by(Inspection.culvert_id)
        .subquery()
    )
    latest = {
        i.culvert_id: i
        for i in s.scalars(
            select(Inspection)
            .options(*SUMMARY_ONLY)
            .join(
                latest_seq,
                (Inspection.culvert_id == latest_seq.c.culvert_id)
                & (Inspection.seq == latest_seq.c.seq),
            )
        ).all()
    }
    labels = label_counts(s, [i.id for i in latest.values()])
    out = []
    for c in culverts:
        li = latest.get(c.id)
        out.append(
            {
                "id": c.id,
                "name": c.name,
                "asset_id": c.asset_id,
                "owner": c.owner,
                "length_m": c.length_m,
                "diameter_m": c.diameter_m,
                "inspections": int(counts.get(c.id, 0)),
                "latest": inspection_summary(li, labels.get(li.id, {})) if li else None,
            }
        )
    return out


def _track_json(t: Track) -> dict[str, Any]:
    return {
        "id": t.id,
        "key": t.track_key,
        "status": t.status,
        "kind": t.kind,
        "label": t.label,
        "x_min_m": t.x_min_m,
        "x_max_m": t.x_max_m,
        "angle_start_rad": t.angle_start_rad,
        "angle_end_rad": t.angle_end_rad,
        "clock": t.clock,
        "ever_confirmed": t.ever_confirmed,
        "area_growth_since_first": t.area_growth_since_first,
        "entries": [
            {
                "inspection_id": e.inspection_id,
                "seq": e.seq,
                "status": e.status,
                "label": e.label,
                "kind": e.kind,
                "finding_id": e.finding_id,
                "x_ref_m": e.x_ref_m,
                "area_m2": e.area_m2,
                "area_ratio": e.area_ratio,
                "coverage": e.coverage,
                "seen": e.x_min_m is not None,
                "patch": [e.x_min_m, e.x_max_m, e.angle_start_rad, e.angle_end_rad]
                if e.x_min_m is not None
                else None,
            }
            for e in t.entries
        ],
    }


def get_culvert(s: Session, culvert_id: str) -> Culvert:
    c = s.get(Culvert, culvert_id)
    if c is None:
        raise NotFound(f"no culvert {culvert_id!r}")
    return c


def culvert_page(s: Session, culvert_id: str) -> dict[str, Any]:
    """A culvert, its inspections (oldest first) and its defect tracks with every entry."""
    c = get_culvert(s, culvert_id)
    # The page shows none of the runs' JSON documents nor the entries' data: left unread.
    insps = s.scalars(
        select(Inspection)
        .where(Inspection.culvert_id == c.id)
        .order_by(Inspection.seq)
        .options(*SUMMARY_ONLY)
    ).all()
    labels = label_counts(s, [i.id for i in insps])
    tracks = s.scalars(
        select(Track)
        .where(Track.culvert_id == c.id)
        .options(selectinload(Track.entries).defer(TrackEntry.data))
        .order_by(Track.track_key)
    ).all()
    return {
        "culvert": culvert_summary(c),
        "inspections": [inspection_summary(i, labels.get(i.id, {})) for i in insps],
        "tracks": [_track_json(t) for t in tracks],
    }


def culvert_state(s: Session, c: Culvert) -> tuple[Any, ...]:
    """What :func:`culvert_page` is made of, as a fingerprint: the culvert's record and
    sections, its inspections (id, position) and its tracks (how many, the newest id).
    Inspections never change once imported, and tracks change only in an import into the
    culvert, which adds an inspection (a rewind also makes the later tracks again, under new
    ids): the same fingerprint is the same page. Three small indexed queries."""
    import json

    insps = s.execute(
        select(Inspection.id, Inspection.seq)
        .where(Inspection.culvert_id == c.id)
        .order_by(Inspection.seq)
    ).all()
    n_tracks, last_track = s.execute(
        select(func.count(Track.id), func.max(Track.id)).where(Track.culvert_id == c.id)
    ).one()
    record = json.dumps(culvert_summary(c), sort_keys=True, default=str)
    return record, tuple(map(tuple, insps)), n_tracks, last_track


def track_cells(page: dict[str, Any]) -> list[list[dict[str, Any] | None]]:
    """Per track (in :func:`culvert_page`'s order): its entry in each inspection (oldest
    first), None where it has none. A track has at most one entry per inspection."""
    col = {insp["id"]: k for k, insp in enumerate(page["inspections"])}
    out: list[list[dict[str, Any] | None]] = []
    for t in page["tracks"]:
        row: list[dict[str, Any] | None] = [None] * len(col)
        for e in t["entries"]:
            k = col.get(e["inspection_id"])
            if k is not None and row[k] is None:
                row[k] = e
        out.append(row)
    return out


def _anchor(key: str) -> str:
    return "trk-" + "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in key)


def wall_maps(
    page: dict[str, Any], cells: list[list[dict[str, Any] | None]] | None = None
) -> list[dict[str, Any]]:
    """One unrolled wall map per inspection, newest first: every track that has an entry in
    it, at the patch seen then (else its latest one), coloured by its status then. The maps
    are the report's (``report.wallmap``) in the history page's status colours."""
    from markupsafe import Markup

    length = max(
        [float(page["culvert"]["length_m"] or 10.0)] + [t["x_max_m"] + 1.0 for t in page["tracks"]]
    )
    cells = track_cells(page) if cells is None else cells
    out = []
    for k in reversed(range(len(page["inspections"]))):
        insp = page["inspections"][k]
        items, rules = [], []
        sel = f"#map-{insp['id']} svg.wallmap"
        for t, row in zip(page["tracks"], cells, strict=True):
            e = row[k]
            if e is None:
                continue
            x0, x1, a0, a1 = e["patch"] or (
                t["x_min_m"],
                t["x_max_m"],
                t["angle_start_rad"],
                t["angle_end_rad"],
            )
            href = "#" + _anchor(t["key"])
            items.append(
                MapItem(
                    x0,
                    x1,
                    a0,
                    a1,
                    number=t["key"].lstrip("T").lstrip("0") or "0",
                    href=href,
                    title=f"{t['key']}: {e['status'].replace('_', ' ')}, {e['kind'] or ''}",
                )
            )
            col = STATUS_HEX.get(e["status"], "#1f77b4")
            a = f'{sel} a[href="{href}"]'
            rules.append(f"{a} .roi{{fill:{col};stroke:{col}}}{a} .pin{{fill:{col}}}")
        out.append(
            {
                "inspection": insp,
                # our own drawing code (it escapes its texts); the CSS holds only track keys
                # made of letters and digits and the fixed status colours
                "svg": Markup(wall_map_svg(items, length)),
                "css": Markup("".join(rules)),
            }
        )
    return out


def track_plots(page: dict[str, Any], width: float = 168, height: float = 44) -> dict[str, Any]:
    """Per track key, an SVG of its measured area (m2) over the culvert's inspections: one
    point per inspection that measured it (its title the inspection and the figure), joined
    in order; x is the inspection's place in the culvert's list, y from 0 to the track's
    largest area. Tracks with no measured area get none."""
    from markupsafe import Markup, escape

    seqs = [i["seq"] for i in page["inspections"]]
    n = len(seqs)
    out: dict[str, Any] = {}
    for t in page["tracks"]:
        pts = [
            (seqs.index(e["seq"]), float(e["area_m2"]), e["status"])
            for e in t["entries"]
            if e["seq"] in seqs and _finite(e["area_m2"]) is not None
        ]
        if not pts:
            continue
        top = max(a for _, a, _ in pts) or 1.0
        xy = [
            (
                8 + (width - 16) * (k / (n - 1) if n > 1 else 0.5),
                height - 8 - (height - 16) * a / top,
                a,
                st,
                k,
            )
            for k, a, st in pts
        ]
        marks = "".join(
            f'<circle class="pt" cx="{x:.1f}" cy="{y:.1f}" r="3" '
            f'fill="{STATUS_HEX.get(st, "#1f77b4")}"><title>#{seqs[k] + 1}: '
            f"{a:.3f} m\u00b2, {escape(st.replace('_', ' '))}</title></circle>"
            for x, y, a, st, k in xy
        )
        line = " ".join(f"{x:.1f},{y:.1f}" for x, y, *_ in xy)
        out[t["key"]] = Markup(
            f'<svg class="trackplot" width="{width:.0f}" height="{height:.0f}" '
            f'viewBox="0 0 {width:.0f} {height:.0f}" role="img" '
            f'aria-label="measured area of {escape(t["key"])} over inspections">'
            f'<line x1="8" y1="{height - 8:.0f}" x2="{width - 8:.0f}" y2="{height - 8:.0f}" '
            f'stroke="#9aa5b4"/><polyline points="{line}" fill="none" stroke="#5b6676"/>'
            f"{marks}</svg>"
        )
    return out


def condition_trend(
    page: dict[str, Any], width: float = 640, height: float = 150
) -> dict[str, Any]:
    """Per inspection: confirmed (+ partially) findings and the track statuses, and the
    points of a line of the confirmed count and of the new + grown count."""
    rows = []
    for i in page["inspections"]:
        lab, tc = i["labels"], i["track_counts"]
        rows.append(
            {
                "inspection": i,
                "confirmed": lab.get("Confirmed", 0),
                "partially": lab.get("Partially Confirmed", 0),
                "statuses": {st: int(tc.get(st, 0)) for st in TREND_STATUSES},
            }
        )
    top = max(
        [1]
        + [r["confirmed"] + r["partially"] for r in rows]
        + [r["statuses"]["new"] + r["statuses"]["grown"] for r in rows]
    )
    n = len(rows)

    def pts(vals: list[int]) -> str:
        if n == 0:
            return ""
        xs = [40 + (width - 60) * (k / (n - 1) if n > 1 else 0.5) for k in range(n)]
        return " ".join(
            f"{x:.1f},{height - 25 - (height - 45) * v / top:.1f}"
            for x, v in zip(xs, vals, strict=True)
        )

    return {
        "rows": rows,
        "width": width,
        "height": height,
        "top": top,
        "confirmed_points": pts([r["confirmed"] + r["partially"] for r in rows]),
        "changed_points": pts([r["statuses"]["new"] + r["statuses"]["grown"] for r in rows]),
        "labels": [
            (40 + (width - 60) * (k / (n - 1) if n > 1 else 0.5), r["inspection"]["seq"] + 1)
            for k, r in enumerate(rows)
        ],
    }


def get_inspection(s: Session, inspection_id: int) -> Inspection:
    insp = s.get(Inspection, inspection_id)
    if insp is None:
        raise NotFound(f"no inspection {inspection_id}")
    return insp


def finding_json(f: FindingRow) -> dict[str, Any]:
    return {
        "id": f.id,
        "key": f.finding_key,
        "scene": f.scene,
        "waypoint": f.waypoint,
        "label": f.label,
        "kind": f.kind,
        "description": f.description,
        "rationale": f.rationale,
        "confidence": f.confidence,
        "x_m": f.x_m,
        "clock": f.clock,
        "clock_label": f.clock_label,
        "size_m": [f.size_along_m, f.size_around_m] if f.size_along_m is not None else None,
        "closeups": [c.sha256 for c in f.closeups if c.sha256],
        "box": (f.data or {}).get("box"),
    }


def inspection_page(s: Session, inspection_id: int) -> dict[str, Any]:
    insp = get_inspection(s, inspection_id)
    labels = label_counts(s, [insp.id]).get(insp.id, {})
    return {
        **inspection_summary(insp, labels),
        "findings": [finding_json(f) for f in insp.findings],
        "notes": list(insp.notes or []),
    }


def review_state(s: Session, inspection_id: int) -> str:
    """The fingerprint of an inspection's review form without anyone's answers (the
    inspection never changes once imported: its run's manifest); a 404 for an unknown one."""
    got = s.scalar(select(Inspection.manifest_sha256).where(Inspection.id == inspection_id))
    if got is None:
        raise NotFound(f"no inspection {inspection_id}")
    return got


def review_scenes(s: Session, inspection_id: int) -> dict[str, Any]:
    """An inspection's review form without anyone's answers: its scenes with their frame (the
    findings' numbered boxes over it) and findings. The same for every reviewer."""
    insp = get_inspection(s, inspection_id)
    frames = {
        fr.waypoint: fr
        for fr in s.scalars(select(Frame).where(Frame.inspection_id == insp.id)).all()
        if fr.waypoint is not None and fr.sha256
    }
    findings = s.scalars(
        select(FindingRow)
        .where(FindingRow.inspection_id == insp.id)
        .order_by(FindingRow.x_m)
        .options(selectinload(FindingRow.closeups))  # one query, not one per finding
    ).all()
    scenes: dict[str, dict[str, Any]] = {}
    for f in sorted(findings, key=lambda f: (f.scene, f.x_m or 0.0, f.finding_key)):
        sc = scenes.setdefault(
            f.scene,
            {
                "scene": f.scene,
                "frame_row": frames.get(f.waypoint) if f.waypoint is not None else None,
                "frame": None,
                "findings": [],
            },
        )
        sc["findings"].append(finding_json(f))
    for sc in scenes.values():
        sc["frame"] = _scene_overlay(s, sc.pop("frame_row"), sc["findings"])
    return {
        "inspection": inspection_summary(insp, {}),
        "scenes": list(scenes.values()),
        "findings": len(findings),
    }


def kept_review_scenes(s: Session, inspection_id: int, cache: StateCache[Any]) -> dict[str, Any]:
    """:func:`review_scenes`, made once per inspection and kept in ``cache`` (a 404 for an
    unknown inspection). Read-only: :func:`review_page` copies what it adds answers to."""
    got: dict[str, Any] = cache.get(
        ("review", inspection_id),
        review_state(s, inspection_id),
        lambda: review_scenes(s, inspection_id),
    )
    return got


def review_page(
    s: Session, inspection_id: int, reviewer_id: int, scenes: dict[str, Any] | None = None
) -> dict[str, Any]:
    """An inspection's scenes with their frame, findings and the reviewer's own answers.
    ``scenes``: :func:`review_scenes` of the inspection when the caller keeps it (it is left
    as it is: the answers go into copies)."""
    static = review_scenes(s, inspection_id) if scenes is None else scenes
    iid = static["inspection"]["id"]
    mine = {
        r.finding_id: r
        for r in s.scalars(
            select(FindingReview)
            .join(FindingRow, FindingReview.finding_id == FindingRow.id)
            .where(FindingRow.inspection_id == iid, FindingReview.reviewer_id == reviewer_id)
        ).all()
    }
    scene_mine = {
        r.scene: r
        for r in s.scalars(
            select(SceneReview).where(
                SceneReview.inspection_id == iid, SceneReview.reviewer_id == reviewer_id
            )
        ).all()
    }
    out = []
    for sc in static["scenes"]:
        r2 = scene_mine.get(sc["scene"])
        out.append(
            {
                **sc,
                "findings": [
                    {**f, "review": _review_json(mine.get(f["id"]))} for f in sc["findings"]
                ],
                "missed": None if r2 is None else r2.missed,
                "comment": "" if r2 is None else r2.comment,
            }
        )
    done = sum(1 for sc in out for f in sc["findings"] if f["review"])
    return {
        "inspection": static["inspection"],
        "scenes": out,
        "reviewed": done,
        "findings": static["findings"],
    }


def _review_json(r: FindingReview | None) -> dict[str, Any] | None:
    if r is None:
        return None
    return {
        "id": r.id,
        "verdict": r.verdict,
        "description_score": r.description_score,
        "comment": r.comment,
        "updated_at": r.updated_at.isoformat(),
    }


def _scene_overlay(
    s: Session, frame: Frame | None, findings: list[dict[str, Any]]
) -> dict[str, Any] | None:
    """A scene's camera-1 frame with every finding's numbered box over it (the report's
    overlay), for the ``frame_overlay`` macro."""
    from culvert_vision.archive.models import Blob
    from culvert_vision.report.render import overlay_boxes

    if frame is None or frame.sha256 is None:
        return None
    blob = s.get(Blob, frame.sha256)
    w, h = (blob.width or 1280, blob.height or 720) if blob else (1280, 720)
    boxes = []
    for n, f in enumerate(findings, 1):
        f["number"] = n
        box = f.get("box")
        if box:
            boxes.append((tuple(box), str(n), f["label"], True))
    return {
        "href": f"/images/{frame.sha256}",
        "sid": "",
        "width": w,
        "height": h,
        "finding_id": "scene",
        "boxes": overlay_boxes(boxes, w, h),
    }


def image_allowed(s: Session, sha256: str) -> bool:
    """Whether a sha256 is a file of some inspection (the image route serves nothing else)."""
    from culvert_vision.archive.models import InspectionFile

    return (
        s.scalar(select(InspectionFile.id).where(InspectionFile.sha256 == sha256).limit(1))
        is not None
    )


def metrics_scope(s: Session, inspection: int | None, culvert: str | None) -> list[int] | None:
    """The inspections whose reviews the metrics of one inspection or one culvert cover (None:
    everything); a 404 for an unknown one."""
    if inspection is not None:
        return [get_inspection(s, inspection).id]
    if culvert is not None:
        return [i["id"] for i in culvert_page(s, culvert)["inspections"]]
    return None


def metrics_for(
    s: Session,
    user: User,
    inspection: int | None,
    culvert: str | None,
    cache: Any = None,
    *,
    offset: int = 0,
    limit: int | None = None,
) -> dict[str, Any]:
    """The reviewer metrics of one inspection, one culvert or everything, as ``user`` may see
    them (a reviewer's per-reviewer rows are only their own): the summary (groups, reviewers,
    overall; ``cache``: a :class:`~.reviews.MetricsCache`) and one page of ``limit`` scene
    rows from ``offset``, the newest inspections first (``scenes``: how many there are;
    ``next_offset``/``prev_offset``: the neighbouring pages, None at an end). A whole archive
    has tens of thousands of scenes: the downloads (metrics.csv, metrics.json) hold them all."""
    from culvert_vision.archive.services import reviews as rv

    limit = rv.SCENE_PAGE if limit is None else limit
    ids = metrics_scope(s, inspection, culvert)
    if cache is not None:
        out = cache.get(s, (inspection, culvert), ids)
    else:
        out = rv.metrics_summary(s, inspection_ids=ids)
    if rv.visible_reviewer(user) is not None:  # a reviewer sees only their own row
        out["per_reviewer"] = {k: v for k, v in out["per_reviewer"].items() if k == user.username}
    out["per_scene"] = rv.scene_page(s, inspection_ids=ids, limit=limit, offset=offset)
    out["scene_offset"], out["scene_limit"] = offset, limit
    out["next_offset"] = offset + limit if offset + limit < out["scenes"] else None
    out["prev_offset"] = max(0, offset - limit) if offset > 0 else None
    out["scope"] = {"inspection": inspection, "culvert": culvert}
    return out
