"""The inspection report: one self-contained HTML file (images as data URLs, inline CSS, no
script, no external resource) readable offline on a tablet, and an optional PDF of it.

The page is built in two steps: named stages turn the run folder into the page's data
(:func:`build_report_page`: header and cards, counts, evaluation, wall map, index, one section
per finding, footer), and Jinja2 templates with autoescaping (``templates/report.html.j2``)
render it, the same templates and escaping as the archive's web pages. Every text that came
from a model, a file or a user is data, never markup.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
import warnings
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from html import escape
from pathlib import Path
from typing import TYPE_CHECKING, Any

from culvert_vision import __version__
from culvert_vision.core.kinds import KEYWORD_KINDS
from culvert_vision.report.findings import LABELS, Finding, Summary, write_findings_csv
from culvert_vision.report.images import (
    CLOSEUP_JPEG_QUALITY,
    CLOSEUP_MAX_PX,
    FRAME_JPEG_QUALITY,
    FRAME_MAX_PX,
    data_url,
    downscale,
    label_hex,
    load_rgb,
)
from culvert_vision.report.templating import badge_class, duration, fmt, make_environment
from culvert_vision.report.wallmap import MapItem, wall_map_svg
from culvert_vision.runfolder import (
    RunFolder,
    atomic_write_text,
    read_run,
    sha256_file,
    vlm_times,
)

if TYPE_CHECKING:
    import jinja2
    from markupsafe import Markup

TWO_PI = 2.0 * math.pi


def html_head(title: str, css: str) -> list[str]:
    """The lines of a self-contained page up to ``<body>``: ``title`` (escaped here) and
    ``css`` inline, and a policy that allows no script and no network (the same head the
    templates' ``partials/head.html.j2`` renders)."""
    env = make_environment()
    text = env.get_template("partials/head.html.j2").render(title=title, css=_markup(css))
    return text.rstrip("\n").split("\n")


def esc(v: Any) -> str:
    """Escaped text of any value ('' for None)."""
    return "" if v is None else escape(str(v), quote=True)


_fmt = fmt
_duration = duration


def _markup(text: str) -> Markup:
    """Text that our own code drew (SVG, CSS) and escaped itself, for a template to keep."""
    from markupsafe import Markup

    return Markup(text)  # our drawing code escapes the texts it draws


# -- the page's data -----------------------------------------------------------------------
@dataclass(frozen=True)
class Card:
    """One summary card: ``value`` large, then ``small`` (a unit) and ``sub`` (a second
    line)."""

    key: str
    value: str
    small: str = ""
    sub: str = ""


@dataclass(frozen=True)
class OverlayBox:
    """One ROI box drawn over a shared frame, in the frame's pixels, with its number tag."""

    x: float
    y: float
    w: float
    h: float
    colour: str
    stroke: float
    strong: bool
    tag: str
    tag_x: float
    tag_y: float
    tag_w: float
    tag_h: float
    tag_fill: str
    font_px: float


@dataclass(frozen=True)
class FrameView:
    """A finding's camera-1 frame: a ``<use>`` of the shared copy ``sid`` with the boxes."""

    sid: str
    width: int
    height: int
    finding_id: str
    boxes: list[OverlayBox]


@dataclass(frozen=True)
class CloseupView:
    number: int
    path: str
    url: str | None  # None: missing or unreadable (the reason is in the section's warnings)
    pose: str


@dataclass(frozen=True)
class IndexRow:
    number: int
    id: str
    anchor: str
    x: str
    clock: str
    size: str
    kind: str
    label: str | None
    description: str


@dataclass
class FindingSection:
    """One finding's section; ``condition`` is its optional condition block (rendered by
    ``partials/finding_condition.html.j2`` when set: ``title``, ``rows`` of (name, value),
    ``figure`` {``url``, ``alt``, ``caption``})."""

    number: int
    id: str
    anchor: str
    label: str | None
    kind: str
    where: str
    size: str
    frame: FrameView | None
    frame_path: str | None
    waypoint: int | None
    rationale: str
    description: str
    rows: list[tuple[str, str]]
    provenance: list[str]
    closeups: list[CloseupView]
    no_closeup_note: bool
    warnings: list[str]
    condition: dict[str, Any] | None = None
    condition_html: Markup | None = None
    #: a tiled finding's mosaic: (data URL, caption)
    mosaic: tuple[str, str] | None = None
    #: the facts of the printed report's compact entry: the view, the codes and measurements
    print_rows: list[tuple[str, str]] = field(default_factory=list)


@dataclass(frozen=True)
class EvaluationPanel:
    rows: list[tuple[str, str]]
    missed: str | None


@dataclass(frozen=True)
class LegendEntry:
    colour: str
    text: str
    truth: bool = False


@dataclass
class ReportPage:
    """Everything the report template shows; ``condition`` is the optional condition summary
    (rendered by ``partials/condition_summary.html.j2`` when set: ``title``, ``rows`` of
    (name, value), ``note``)."""

    title: str
    culvert: str
    mission_id: str
    date: str
    status: str
    cards: list[Card]
    label_rows: list[tuple[str | None, int]]
    kind_rows: list[tuple[str, int, float]]
    evaluation: EvaluationPanel | None
    wall_map: Markup
    legend: list[LegendEntry]
    index: list[IndexRow]
    sections: list[FindingSection]
    version: str
    generated: str
    run_name: str
    notes: list[str]
    frames: list[tuple[str, int, int, str]] = field(default_factory=list)
    condition: dict[str, Any] | None = None
    #: the condition coding's summary as the condition module draws it (it escapes its texts)
    condition_html: Markup | None = None
    #: the shares of the wall each camera saw at each resolution (``coverage.json``)
    coverage: Any = None


def _angle_of_clock(clock_h: float) -> float:
    return (clock_h / 12.0 * TWO_PI) % TWO_PI


def _patch(f: Finding, radius_m: float | None) -> tuple[float, float, float, float] | None:
    if f.extent is not None:
        e = f.extent
        return e.x_min_m, e.x_max_m, e.angle_start_rad, e.angle_end_rad
    if f.x_m is None or f.clock is None:
        return None
    a = _angle_of_clock(f.clock)
    along, around = f.size_m if f.size_m else (0.1, 0.1)
    half = 0.5 * around / (radius_m or 0.6)
    return f.x_m - along / 2, f.x_m + along / 2, a - half, a + half


def _where(f: Finding) -> str:
    if not f.placed:
        return "not placed on the wall"
    return f"x = {f.x_m:.2f} m · {f.clock_text}"


def _badge(label: str | None) -> str:
    """A label's badge as HTML text (for pages not yet on the templates)."""
    return f'<span class="badge {badge_class(label)}">{esc(label or "Not assessed")}</span>'


class ReportImages:
    """Loads the run's images and hands out their URLs for the page; records problems for the
    finding. This one embeds data URLs (the report stands alone); the archive's live pages
    override :meth:`frame_url` and :meth:`closeup_url` to link its signed-in image route."""

    def __init__(self, run: RunFolder) -> None:
        self.run = run
        self.frames: dict[str, tuple[str, int, int, str]] = {}

    def path(self, rel: str | None, problems: list[str]) -> Path | None:
        if not rel:
            return None
        p = self.run.resolve(rel)
        if p is None:
            problems.append(f"image path {rel!r} points outside the run folder; not shown")
            return None
        if not p.is_file():
            problems.append(f"image {rel} is missing from the run folder")
            return None
        return p

    def frame_url(self, rel: str, p: Path, problems: list[str]) -> tuple[str, int, int] | None:
        """URL and size of a frame as shown (downscaled to ``FRAME_MAX_PX``)."""
        try:
            img = downscale(load_rgb(p), FRAME_MAX_PX)
        except OSError as exc:
            problems.append(f"frame {rel} could not be read ({exc})")
            return None
        return data_url(img, quality=FRAME_JPEG_QUALITY), img.size[0], img.size[1]

    def closeup_url(self, rel: str, p: Path, problems: list[str]) -> str | None:
        try:
            img = downscale(load_rgb(p), CLOSEUP_MAX_PX)
        except OSError as exc:
            problems.append(f"close-up {rel} could not be read ({exc})")
            return None
        return data_url(img, quality=CLOSEUP_JPEG_QUALITY)

    def frame_ref(self, rel: str | None, problems: list[str]) -> tuple[str, int, int] | None:
        """Id and size of the shared copy of a frame (loaded on first use)."""
        if rel in self.frames:
            sid, w, h, _ = self.frames[rel]
            return sid, w, h
        p = self.path(rel, problems)
        if p is None or rel is None:
            return None
        got = self.frame_url(rel, p, problems)
        if got is None:
            return None
        url, w, h = got
        sid = f"frame-{len(self.frames) + 1}"
        self.frames[rel] = (sid, w, h, url)
        return sid, w, h

    def closeup(self, rel: str, sha: str | None, problems: list[str]) -> str | None:
        p = self.path(rel, problems)
        if p is None:
            return None
        if sha and sha256_file(p) != sha.lower():
            problems.append(f"close-up {rel}: sha256 differs from findings.json (file changed?)")
        return self.closeup_url(rel, p, problems)


def overlay_boxes(
    boxes: Sequence[tuple[tuple[float, float, float, float], str, str | None, bool]], w: int, h: int
) -> list[OverlayBox]:
    """Boxes (box in 0-1, tag, label, emphasised) in a w x h frame's pixels, emphasised last
    so they are drawn on top; neighbours thin and grey, so the finding stands out."""
    lw = max(w, h) / 320
    fs = max(h / 26, 11.0)
    out = []
    for box, tag, label, strong in sorted(boxes, key=lambda b: b[3]):
        x0, y0, x1, y1 = box[0] * w, box[1] * h, box[2] * w, box[3] * h
        width = 2 * lw if strong else lw
        th = fs * 1.25
        ty = y0 - th - width if y0 - th - width > 0 else y1 + width
        tw = fs * (0.65 * len(tag) + 0.6)
        tx = min(max(x0, 0.0), w - tw)
        out.append(
            OverlayBox(
                x=x0,
                y=y0,
                w=x1 - x0,
                h=y1 - y0,
                colour=label_hex(label) if strong else "#ebebeb",
                stroke=width,
                strong=strong,
                tag=tag,
                tag_x=tx,
                tag_y=ty,
                tag_w=tw,
                tag_h=th,
                tag_fill=label_hex(label) if strong else "#3c3c3c",
                font_px=fs,
            )
        )
    return out


def frame_view(
    images: ReportImages,
    f: Finding,
    neighbours: list[tuple[int, Finding]],
    number: int,
    problems: list[str],
) -> FrameView | None:
    """The camera-1 frame with the finding's box (and, thin, its neighbours' boxes) over one
    shared copy of the frame: a frame with five ROIs is embedded once, not five times."""
    ref = images.frame_ref(f.frame, problems)
    if ref is None:
        return None
    sid, w, h = ref
    boxes = [(g.box, str(n), g.label, g.id == f.id) for n, g in neighbours]
    if not any(b[3] for b in boxes):
        boxes.append((f.box, str(number), f.label, True))
    return FrameView(sid, w, h, f.id, overlay_boxes(boxes, w, h))


def _frame_records(obj: Any, depth: int = 0) -> Iterator[dict[str, Any]]:
    """Dicts in a journal event that describe a camera-1 frame (path under frames/, x_m)."""
    if depth > 4:
        return
    if isinstance(obj, dict):
        path, x = obj.get("path"), obj.get("x_m")
        if isinstance(path, str) and path.startswith("frames/") and isinstance(x, int | float):
            yield obj
        for v in obj.values():
            yield from _frame_records(v, depth + 1)


def _waypoints_x(run: RunFolder) -> list[float]:
    """Where camera-1 frames were taken, from the journal (wherever the event nests them)."""
    xs = {round(float(r["x_m"]), 3) for e in run.journal for r in _frame_records(e)}
    return sorted(x for x in xs if math.isfinite(x))


def kind_rows(findings: list[Finding]) -> list[tuple[str, int, float]]:
    """(kind, count, bar width in px) of the findings not assessed Not Confirmed."""
    counts = Counter(f.kind for f in findings if f.label != "Not Confirmed")
    if not counts:
        return []
    top = max(counts.values())
    return [(k, counts[k], 120 * counts[k] / top) for k in KEYWORD_KINDS if k in counts]


def label_rows(findings: list[Finding]) -> list[tuple[str | None, int]]:
    """(label, count) for every label, and 'not assessed' when there are such findings."""
    counts: Counter[str | None] = Counter(f.label for f in findings)
    return [
        (lab, counts.get(lab, 0)) for lab in (*LABELS, None) if lab is not None or counts.get(None)
    ]


def evaluation_panel(ev: dict[str, Any]) -> EvaluationPanel:
    """The rows of the 'against ground truth' panel from :func:`evaluate_run`'s result."""

    def pct(v: Any) -> str:
        return "–" if v is None else f"{100 * v:.0f} %"

    loc = ev.get("localisation_error_m", {})
    acc = ev.get("assessment", {})
    rows = [
        (
            "proposal recall",
            f"{pct(ev.get('recall'))} ({ev.get('detected')}/{ev.get('defects')} defects)",
        ),
        (
            "proposal precision",
            f"{pct(ev.get('precision'))} "
            f"({ev.get('true_positives')}/{ev.get('proposals')} proposals)",
        ),
        (
            "localisation error",
            f"median {fmt(loc.get('median'), 2, ' m')}, max {fmt(loc.get('max'), 2, ' m')}",
        ),
        ("assessment accuracy", pct(acc.get("accuracy"))),
    ]
    if acc.get("confirmed"):
        rows.append(
            (
                "Confirmed that are real",
                f"{pct(acc.get('confirmed_precision'))} "
                f"({acc.get('confirmed_real')}/{acc.get('confirmed')} Confirmed findings "
                "match a true defect)",
            )
        )
    q = ev.get("closeup_quality") or {}
    if q.get("rois_with_pose"):
        rows.append(
            (
                "close-ups",
                f"ROI in frame {pct((q.get('roi_in_frame') or {}).get('mean'))} (mean), "
                f"range {fmt((q.get('range_m') or {}).get('median'), 2, ' m')}, "
                f"obliquity {fmt((q.get('obliquity_deg') or {}).get('median'), 0, '°')} (medians)",
            )
        )
    missed = ev.get("missed_defects") or []
    return EvaluationPanel(rows, ", ".join(missed) if missed else None)


def _diameter_m(run: RunFolder) -> float | None:
    """Culvert diameter: the simulator's truth, else the mission's nominal radius."""
    for src in ((run.truth or {}).get("culvert"), (run.mission or {}).get("config")):
        if isinstance(src, dict):
            r = src.get("radius_m", src.get("nominal_radius_m"))
            if isinstance(r, int | float) and r > 0:
                return 2.0 * float(r)
    return None


def _truth_note(f: Finding, ev: dict[str, Any], truth: dict[str, Any]) -> str:
    """What the finding is against the simulator's truth: its defect, or a false alarm."""
    kinds = {str(d.get("id")): str(d.get("kind", "")) for d in truth.get("defects", []) or []}
    for m in ev.get("matches", []):
        if m.get("finding") == f.id:
            d = str(m.get("defect"))
            return (
                f"defect {d} ({kinds.get(d, '?')}), IoU {m['iou']:.2f}, "
                f"centre off by {m['error_m']:.2f} m"
            )
    return "not placed, so not matched" if not f.placed else "false alarm: no true defect here"


def provenance_lines(f: Finding, times: dict[str, dict[str, float]]) -> list[str]:
    """'proposal: backend · model · prompt · took · answered at' and the same for the
    assessment; empty when the finding records none."""
    pv = f.provenance
    if pv is None:
        return []
    keys = {
        "proposal": f"propose:W{f.waypoint:02d}" if f.waypoint is not None else "",
        "assessment": f"assess:{f.id}",
    }
    parts = []
    for name, c in (("proposal", pv.proposal), ("assessment", pv.assessment)):
        if c is None:
            continue
        t = times.get(keys[name], {})
        latency = c.latency_s if c.latency_s is not None else t.get("latency_s")
        when = t.get("answered_s")
        bits = " · ".join(
            str(v)
            for v in (
                c.backend,
                c.model,
                c.prompt and f"prompt {c.prompt}",
                latency is not None and f"took {latency:.1f} s",
                when is not None and f"answered at t = {duration(when)}",
            )
            if v
        )
        parts.append(f"{name}: {bits or '–'}")
    return parts


def summary_cards(run: RunFolder, fl: list[Finding]) -> list[Card]:
    """The summary cards: culvert, length covered, waypoints, findings, labels, time."""
    s = run.findings.summary
    labels = Counter(f.label for f in fl)
    diameter = _diameter_m(run)
    length = s.length_covered_m
    return [
        Card("Culvert", f"Ø {diameter:.2f}", small="m")
        if diameter
        else Card("Culvert", run.scene or "culvert"),
        Card("Length covered", fmt(length, 1), small="m")
        if length is not None
        else Card("Length covered", "–"),
        Card("Waypoints", str(s.n_waypoints if s.n_waypoints is not None else "–")),
        Card("Findings", str(len(fl))),
        Card(
            "Confirmed",
            str(labels.get("Confirmed", 0)),
            small=f"+ {labels.get('Partially Confirmed', 0)} partially",
        ),
        Card("Not confirmed", str(labels.get("Not Confirmed", 0))),
        Card(
            "Mission time",
            duration(s.sim_time_s),
            sub=f"simulated; {duration(s.wall_time_s)} wall clock",
        )
        if run.scene and s.sim_time_s is not None
        else Card("Mission time", duration(s.wall_time_s)),
        *_field_time_card(s),
    ]


def _field_time_card(s: Summary) -> list[Card]:
    """Field time portal to portal beside its physical floor (runs before issue 26: none)."""
    if s.field_time_s is None:
        return []
    sub = f"to the {s.exit} portal" if s.exit else "to the last robot work"
    if s.floor_s:
        sub += f"; floor {duration(s.floor_s)} ({s.field_time_s / s.floor_s:.2f}x)"
    return [Card("Field time", duration(s.field_time_s), sub=sub)]


def map_items(
    run: RunFolder, fl: list[Finding], numbers: dict[str, int], radius_m: float | None
) -> list[MapItem]:
    """The findings' patches on the unrolled wall, then the simulator's true defects."""
    items = [
        MapItem(
            *patch,
            number=str(numbers[f.id]),
            href="#" + f.anchor,
            title=f"{numbers[f.id]}. {f.id}: {f.kind}, {f.label or 'not assessed'}, {_where(f)}",
            label=f.label,
        )
        for f in fl
        if (patch := _patch(f, radius_m)) is not None
    ]
    for d in (run.truth or {}).get("defects", []) or []:
        try:
            items.append(
                MapItem(
                    float(d["x_min_m"]),
                    float(d["x_max_m"]),
                    float(d["angle_start_rad"]),
                    float(d["angle_end_rad"]),
                    title=f"true defect {d.get('id', '')}: {d.get('kind', '')}",
                    truth=True,
                )
            )
        except (KeyError, TypeError, ValueError):
            run.notes.append("truth.json: a defect without a usable extent was left off the map")
    return items


def map_legend(has_truth: bool) -> list[LegendEntry]:
    out = [LegendEntry(label_hex(lab), lab or "not assessed") for lab in (*LABELS, None)]
    if has_truth:
        out.append(LegendEntry("", "true defect (simulation)", truth=True))
    return out


def index_rows(fl: list[Finding], numbers: dict[str, int]) -> list[IndexRow]:
    return [
        IndexRow(
            number=numbers[f.id],
            id=f.id,
            anchor=f.anchor,
            x=fmt(f.x_m),
            clock=f.clock_text,
            size=f"{f.size_m[0]:.2f} × {f.size_m[1]:.2f}" if f.size_m else "–",
            kind=f.kind,
            label=f.label,
            description=f.description or "",
        )
        for f in fl
    ]


def finding_section(
    f: Finding,
    number: int,
    neighbours: list[tuple[int, Finding]],
    images: ReportImages,
    times: dict[str, dict[str, float]],
    evaluation: dict[str, Any] | None,
    truth: dict[str, Any],
) -> FindingSection:
    """One finding's section: its frame with boxes, texts, facts, provenance, close-ups and
    every problem met on the way (a missing image is a warning, never a failure)."""
    problems: list[str] = []
    frame = frame_view(images, f, neighbours, number, problems)
    vp = f.viewpoint
    vp_txt = "–"
    if vp is not None:
        vp_txt = (
            f"pan {fmt(vp.pan_deg, 1, '°')}, tilt {fmt(vp.tilt_deg, 1, '°')}, "
            f"x {fmt(vp.x_m, 2, ' m')}"
            if vp.feasible
            else f"unreachable: {vp.reason or 'no reason given'}"
        )
    rows = [
        ("confidence", fmt(f.confidence, 2)),
        ("follow-up probability", fmt(f.follow_up_probability, 2)),
        (
            "wall position",
            _where(f)
            + (f" ({f.clock:.2f} h)" if f.clock is not None else "")
            + (f"; spans x {f.extent.x_min_m:.2f}–{f.extent.x_max_m:.2f} m" if f.extent else ""),
        ),
        ("camera-2 view", vp_txt),
    ]
    if f.merged_from:
        rows.append(("merged from", ", ".join(f.merged_from)))
    if evaluation is not None:
        rows.append(("ground truth (sim)", _truth_note(f, evaluation, truth)))
    shots = []
    for i, c in enumerate(f.closeups, 1):
        pose = ", ".join(
            t
            for t in (
                c.pan_deg is not None and f"pan {c.pan_deg:.1f}°",
                c.tilt_deg is not None and f"tilt {c.tilt_deg:.1f}°",
                c.x_m is not None and f"x {c.x_m:.2f} m",
            )
            if t
        )
        shots.append(CloseupView(i, c.path, images.closeup(c.path, c.sha256, problems), pose))
    return FindingSection(
        number=number,
        id=f.id,
        anchor=f.anchor,
        label=f.label,
        kind=f.kind,
        where=_where(f),
        size=(
            f"{f.size_m[0]:.2f} m along × {f.size_m[1]:.2f} m around"
            if f.size_m
            else "size unknown"
        ),
        frame=frame,
        frame_path=f.frame,
        waypoint=f.waypoint,
        rationale=f.rationale,
        description=f.description or "",
        rows=rows,
        provenance=provenance_lines(f, times),
        closeups=shots,
        no_closeup_note=not shots and (vp is None or vp.feasible),
        warnings=list(f.warnings) + problems,
        print_rows=[rows[3], rows[0]],
    )


def build_report_page(
    run: RunFolder,
    evaluation: dict[str, Any] | None = None,
    *,
    images: ReportImages | None = None,
    condition: Any = None,
) -> ReportPage:
    """The report's data from a decoded run folder (the stages above, in page order);
    ``condition`` (a ``culvert_vision.condition.ConditionReport``) adds the condition summary
    and each coded finding's block."""
    ff = run.findings
    fl = sorted(ff.findings, key=lambda f: f.sort_key)
    numbers = {f.id: i + 1 for i, f in enumerate(fl)}
    truth = run.truth or {}
    radius = (truth.get("culvert") or {}).get("radius_m")
    started = run.started()
    culvert = run.scene or "culvert"
    length = max(
        [
            ff.summary.length_covered_m or 0.0,
            float((truth.get("culvert") or {}).get("length_m") or 0.0),
        ]
        + [f.extent.x_max_m if f.extent else f.x_m or 0.0 for f in fl]
    )
    items = map_items(run, fl, numbers, radius)
    images = images or ReportImages(run)
    times = vlm_times(run.journal)
    by_frame: dict[str | None, list[tuple[int, Finding]]] = {}
    for f in fl:
        by_frame.setdefault(f.frame, []).append((numbers[f.id], f))
    sections = [
        finding_section(
            f,
            numbers[f.id],
            by_frame.get(f.frame, []) if f.frame else [],
            images,
            times,
            evaluation,
            truth,
        )
        for f in fl
    ]
    summary_html = None
    if condition is not None:
        from culvert_vision.condition import report_html as cond_html

        coded = condition.by_finding()
        summary_html = _markup(cond_html.summary_html(condition))
        for sec in sections:
            c = coded.get(sec.id)
            block = cond_html.finding_html(run.path, c)
            sec.condition_html = _markup(block) if block else None
            if c is not None:
                sec.print_rows += [r for r in cond_html.finding_rows(c) if r[0] in PRINT_CODES]
    for sec, f in zip(sections, fl, strict=True):
        sec.mosaic = _mosaic_figure(run, f)
    shades, coverage = _coverage(run)
    return ReportPage(
        title=f"Culvert inspection report · {culvert} · {run.mission_id}",
        culvert=culvert,
        mission_id=run.mission_id,
        date=started.strftime("%d %b %Y, %H:%M UTC") if started else "date unknown",
        status=ff.summary.status or "unknown",
        cards=summary_cards(run, fl),
        label_rows=label_rows(fl),
        kind_rows=kind_rows(fl),
        evaluation=evaluation_panel(evaluation) if evaluation is not None else None,
        wall_map=_markup(wall_map_svg(items, length, waypoints_x=_waypoints_x(run), shades=shades)),
        legend=map_legend(bool(truth.get("defects"))),
        index=index_rows(fl, numbers),
        sections=sections,
        version=__version__,
        generated=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        run_name=run.path.name,
        notes=list(run.notes),
        frames=list(images.frames.values()),
        condition_html=summary_html,
        coverage=coverage,
    )


#: Rows of a finding's condition block its printed compact entry repeats.
PRINT_CODES = frozenset(
    {"PACP", "AASHTO", "condition state", "crack width", "crack length", "area", "extent"}
)

#: Widest a mosaic is drawn in the report (px).
MOSAIC_WIDTH_PX = 1600


def _mosaic_figure(run: RunFolder, f: Finding) -> tuple[str, str] | None:
    """A tiled finding's close-ups as one mosaic registered on the wall (JPEG data URL and
    caption), or None for a finding of one close-up."""
    import base64
    import io

    from PIL import Image

    from culvert_vision.condition.run import _fits, finding_mosaic, is_tiled

    if not is_tiled(f) or f.extent is None:
        return None
    fits = _fits(run.journal)
    circle = fits.get(f.waypoint) if f.waypoint is not None else None
    circle = circle or next(iter(fits.values()), None)
    if circle is None:
        return None
    e = f.extent
    span = max(e.x_max_m - e.x_min_m, (e.angle_end_rad - e.angle_start_rad) * circle.radius_m)
    mos = finding_mosaic(run, f, run.rig, circle, max(0.0015, (span + 0.3) / MOSAIC_WIDTH_PX))
    if mos is None:
        return None
    buf = io.BytesIO()
    Image.fromarray(mos.rgb).save(buf, format="JPEG", quality=82)
    share = getattr(f.viewpoint, "covered_share", None)
    caption = (
        f"Mosaic of the {len(f.closeups)} tiled close-ups registered on the wall (x "
        f"{e.x_min_m:.2f}–{e.x_max_m:.2f} m across, around the wall down, "
        f"{mos.view.cell_m * 1000:.1f} mm a pixel)"
        + (f"; the tiles cover {share:.0%} of the patch" if share is not None else "")
        + "; black: not imaged."
    )
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode(), caption


def _coverage(run: RunFolder) -> tuple[list[Any], Any]:
    """The coverage map's shades and table of a run with ``coverage.json`` (else none)."""
    from culvert_vision.report.coverage import coverage_panel, coverage_shades
    from culvert_vision.runfolder.coverage import read_coverage
    from culvert_vision.runfolder.errors import RunFolderError

    try:
        doc = read_coverage(run.path)
    except RunFolderError as exc:
        run.notes.append(f"coverage map not shown: {exc}")
        return [], None
    if doc is None:
        return [], None
    return coverage_shades(doc), coverage_panel(doc)


def render_report(
    run: RunFolder,
    evaluation: dict[str, Any] | None = None,
    condition: Any = None,
    *,
    env: jinja2.Environment | None = None,
    images: ReportImages | None = None,
    template: str = "report.html.j2",
    **context: Any,
) -> str:
    """The report as HTML text: :func:`build_report_page`, then ``template`` (another
    environment's template may extend ``report.html.j2``; ``context`` is passed to it);
    ``condition`` (a ``culvert_vision.condition.ConditionReport``) adds the condition summary
    and codes."""
    page = build_report_page(run, evaluation, images=images, condition=condition)
    return render_page(page, env=env, template=template, **context)


def render_page(
    page: ReportPage,
    *,
    env: jinja2.Environment | None = None,
    template: str = "report.html.j2",
    **context: Any,
) -> str:
    """A built :class:`ReportPage` through ``template`` (the screen report, or the printed
    one of :mod:`culvert_vision.report.printing`)."""
    env = env or make_environment()
    context.setdefault("title", page.title)
    return env.get_template(template).render(page=page, css=_markup(CSS), **context)


_CSS_TEMPLATE = """
:root{--ink:#1d2430;--muted:#5b6676;--line:#d9dee6;--bg:#f5f7fa;--card:#fff;--accent:#1f4e79;
--conf:@conf@;--part:@part@;--not:@not@;--none:@none@}
*{box-sizing:border-box}
html{-webkit-text-size-adjust:100%}
body{margin:0;font:15px/1.5 -apple-system,BlinkMacSystemFont,"Segoe UI",Roboto,"Helvetica Neue",
Arial,sans-serif;color:var(--ink);background:var(--bg)}
header.top{background:var(--accent);color:#fff;padding:22px 28px 18px}
header.top h1{margin:0 0 4px;font-size:24px;font-weight:600;letter-spacing:.2px}
header.top .sub{opacity:.85;font-size:14px}
main{max-width:1180px;margin:0 auto;padding:18px 20px 40px}
h2{font-size:18px;margin:28px 0 10px;padding-bottom:6px;border-bottom:2px solid var(--line)}
.cards{display:grid;grid-template-columns:repeat(auto-fit,minmax(128px,1fr));gap:10px}
.card{background:var(--card);border:1px solid var(--line);border-radius:8px;padding:10px 14px}
.card .k{font-size:12px;color:var(--muted);text-transform:uppercase;letter-spacing:.4px}
.card .v{font-size:20px;font-weight:600;margin-top:2px}
.card .v small{font-size:13px;font-weight:400;color:var(--muted)}
.card .v .s{display:block;font-size:12px;font-weight:400;line-height:1.3;color:var(--muted)}
.two{display:grid;grid-template-columns:repeat(auto-fit,minmax(280px,1fr));gap:14px;
margin-top:12px}
.panel{background:var(--card);border:1px solid var(--line);border-radius:8px;padding:12px 16px}
.panel h3{margin:0 0 8px;font-size:14px;color:var(--muted);text-transform:uppercase;
letter-spacing:.4px}
table{border-collapse:collapse;width:100%;font-size:14px}
th,td{text-align:left;padding:5px 8px;border-bottom:1px solid var(--line);vertical-align:top}
th{font-weight:600;color:var(--muted);font-size:12px;text-transform:uppercase;
letter-spacing:.3px}
td.n,th.n{text-align:right;font-variant-numeric:tabular-nums}
td.nw{white-space:nowrap}
.bar{display:inline-block;height:9px;border-radius:2px;background:var(--accent);
vertical-align:middle}
.badge{display:inline-block;padding:1px 9px;border-radius:11px;font-size:12px;font-weight:600;
color:#fff;
white-space:nowrap}
.b-conf{background:var(--conf)}.b-part{background:var(--part)}.b-not{background:var(--not)}
.b-none{background:var(--none)}
.chip{display:inline-block;padding:0 8px;border:1px solid var(--line);border-radius:10px;
font-size:12px;
color:var(--muted);background:#fff}
.mapwrap{background:var(--card);border:1px solid var(--line);border-radius:8px;padding:10px;
overflow-x:auto}
svg.wallmap{display:block;width:100%;height:auto;font-family:inherit}
svg .wall{fill:#eef1f5;stroke:#9aa5b4}
svg .invert{fill:#dde8f3}svg .cov{stroke:none}
svg .hour{stroke:#c4ccd7;stroke-dasharray:3 4}
svg .wp{stroke:#7d8a9c;stroke-dasharray:1 3}
svg .tick{stroke:#7d8a9c}
svg .axis{font-size:11px;fill:#5b6676}
svg .side{font-size:10px;fill:#8a95a5;text-transform:uppercase;letter-spacing:.5px}
svg .roi{fill-opacity:.35;stroke-width:1.5}
svg .roi.big{fill-opacity:.1;stroke-dasharray:6 3}
svg .truth{fill:none;stroke:#222;stroke-width:1.2;stroke-dasharray:4 3}
svg .pin{stroke:#fff;stroke-width:1.5}
svg .pintext{font-size:10px;font-weight:700;fill:#fff}
svg a.maplink:hover .pin{stroke:#000}
.legend{font-size:13px;color:var(--muted);margin:6px 2px 0;display:flex;flex-wrap:wrap;gap:14px}
.legend i{display:inline-block;width:12px;height:12px;border-radius:6px;margin-right:5px;
vertical-align:-1px}
.legend i.t{border:1.5px dashed #222;border-radius:0;background:none}
section.finding{background:var(--card);border:1px solid var(--line);border-radius:10px;
margin:18px 0;
padding:14px 18px;break-inside:avoid;page-break-inside:avoid}
section.finding>header{display:flex;flex-wrap:wrap;align-items:center;gap:10px;
margin-bottom:8px}
section.finding h3{margin:0;font-size:18px}
.loc{color:var(--muted);font-size:14px}
.fgrid{display:grid;grid-template-columns:minmax(0,3fr) minmax(0,2fr);gap:16px}
@media (max-width:820px){.fgrid{grid-template-columns:1fr}}
figure{margin:0}
figure img,svg.frame{width:100%;height:auto;border-radius:6px;border:1px solid var(--line);
display:block;background:#111}
figcaption{font-size:12px;color:var(--muted);margin-top:3px}
.closeups{display:grid;grid-template-columns:repeat(auto-fill,minmax(min(100%,420px),1fr));
gap:10px;margin-top:12px}
.missing{padding:30px 10px;text-align:center;color:var(--muted);border:1px dashed var(--line);
border-radius:6px;
font-size:13px}
dl{margin:0;display:grid;grid-template-columns:max-content 1fr;gap:3px 12px;font-size:14px}
dt{color:var(--muted)}dd{margin:0}
.text{white-space:pre-wrap;overflow-wrap:anywhere}
blockquote{margin:4px 0 10px;padding:6px 12px;border-left:3px solid var(--line);
background:#fafbfc}
.warn{color:#8a4b00;font-size:13px}
.toplink{font-size:12px;margin-left:auto}
a{color:var(--accent)}
footer{color:var(--muted);font-size:12px;margin-top:30px;border-top:1px solid var(--line);
padding-top:8px}
@media print{body{background:#fff}header.top{-webkit-print-color-adjust:exact;
print-color-adjust:exact}
.mapwrap{overflow:visible}svg.wallmap{min-width:0!important}.toplink{display:none}
section.finding{border-color:#bbb}}
"""
CSS = (
    _CSS_TEMPLATE.replace("@conf@", label_hex("Confirmed"))
    .replace("@part@", label_hex("Partially Confirmed"))
    .replace("@not@", label_hex("Not Confirmed"))
    .replace("@none@", label_hex(None))
)


def write_report(
    run_dir: str | Path,
    *,
    pdf: bool = False,
    paper: str = "letter",
    pdf_probe: bool = False,
    condition_config: str | Path | None = None,
    culvert: str | Path | None = None,
    warn: Callable[[str], None] | None = None,
    crack_model: str | Path | None = None,
) -> Path:
    """Write ``report.html`` and ``findings.csv`` into the run folder from its files, and the
    condition coding's files (``condition.json``, ``condition_elements.csv``,
    ``findings.geojson`` where the culvert has a site); with ``pdf``, also ``report.pdf`` in
    the print layout on ``paper`` ("letter" or "a4", :mod:`culvert_vision.report.printing`)
    when a PDF engine (headless Chromium) is installed, else a warning says it was skipped
    (``pdf_probe``: with the position marks :mod:`culvert_vision.report.pdfcheck` reads).
    Returns the HTML path. Derived files are replaced atomically (a reader never sees half a
    report); the mission's own records are never touched. ``warn`` is told what the report
    had to leave out (a close-up that cannot be read, a failed coding), for the console."""
    from culvert_vision.condition.export import code_run_for_report

    run = read_run(run_dir)
    condition, csv_extra = code_run_for_report(run, condition_config, culvert, warn, crack_model)
    evaluation = None
    if run.truth is not None:
        from culvert_vision.report.evaluation import evaluate_run

        try:
            evaluation = evaluate_run(run.path, condition)
        except (ValueError, KeyError, TypeError) as exc:
            run.notes.append(f"evaluation against truth.json failed: {exc}")
            if warn is not None:
                warn(run.notes[-1])
    html_path = run.layout.report_html
    from culvert_vision.report.changes_html import changes_section

    changes = changes_section(run.path)  # a revisit opens with what changed
    page = build_report_page(run, evaluation, condition=condition)
    atomic_write_text(html_path, render_page(page, changes_html=changes))
    write_findings_csv(
        sorted(run.findings.findings, key=lambda f: f.sort_key),
        run.layout.findings_csv,
        *csv_extra,
    )
    if pdf:
        from culvert_vision.report.printing import write_print_pdf

        write_print_pdf(
            page, html_path.with_suffix(".pdf"), paper=paper, probe=pdf_probe, changes_html=changes
        )
    return html_path


# -- headless browser ----------------------------------------------------------------------
_BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


def find_browser() -> str | None:
    """A headless-capable Chromium: $CULVERT_VISION_CHROMIUM, else the first on PATH."""
    env = os.environ.get("CULVERT_VISION_CHROMIUM")
    if env:
        return env if shutil.which(env) or Path(env).is_file() else None
    for name in _BROWSERS:
        p = shutil.which(name)
        if p:
            return p
    return None


def run_browser(args: list[str], timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run headless Chromium with a throw-away profile (parallel runs must not share one)."""
    exe = find_browser()
    if exe is None:
        raise FileNotFoundError(
            "no Chromium found (apt-get install chromium, or set CULVERT_VISION_CHROMIUM)"
        )
    with tempfile.TemporaryDirectory(prefix="cv-chromium-") as prof:
        cmd = [
            exe,
            "--headless",
            "--no-sandbox",  # root in containers and CI; the page has no script anyway
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            f"--user-data-dir={prof}",
            *args,
        ]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)


def write_pdf(html_path: str | Path, pdf_path: str | Path | None = None) -> Path | None:
    """Print the report to PDF with headless Chromium; None (and a warning) when none is
    installed or printing fails."""
    html_path = Path(html_path).resolve()
    out = Path(pdf_path) if pdf_path else html_path.with_suffix(".pdf")
    if find_browser() is None:
        warnings.warn(
            "PDF skipped: no PDF engine found (install Debian's chromium or set "
            "CULVERT_VISION_CHROMIUM); report.html is complete without it",
            stacklevel=2,
        )
        return None
    tmp = out.with_name(out.name + ".tmp.pdf")
    res = run_browser(["--no-pdf-header-footer", f"--print-to-pdf={tmp}", html_path.as_uri()])
    if res.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
        warnings.warn(f"PDF skipped: chromium failed ({res.stderr.strip()[-300:]})", stacklevel=2)
        tmp.unlink(missing_ok=True)
        return None
    tmp.replace(out)
    return out
