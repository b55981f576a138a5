"""The inspection report: one self-contained HTML file (images as data URLs, inline CSS, no
script, no external resource) readable offline on a tablet, and an optional PDF of it.

Every text that came from a model, a file or a user goes through :func:`html.escape`: a
rationale is data, never markup.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
import warnings
from collections import Counter
from collections.abc import Iterator
from datetime import UTC, datetime
from html import escape
from pathlib import Path
from typing import Any

from culvert_vision import __version__
from culvert_vision.core.kinds import KINDS
from culvert_vision.report.findings import LABELS, Finding, write_findings_csv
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
from culvert_vision.report.wallmap import MapItem, wall_map_svg
from culvert_vision.runfolder import (
    RunFolder,
    atomic_write_text,
    read_run,
    sha256_file,
    vlm_times,
)

TWO_PI = 2.0 * math.pi


def html_head(title: str, css: str) -> list[str]:
    """The lines of a self-contained page up to ``<body>``: ``title`` (escaped here) and
    ``css`` inline, and a policy that allows no script and no network."""
    return [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        # No script, no network: the file must show the same offline, years later.
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "img-src data:; style-src 'unsafe-inline'\">",
        f"<title>{esc(title)}</title>",
        f"<style>{css}</style></head><body>",
    ]


def esc(v: Any) -> str:
    """Escaped text of any value ('' for None)."""
    return "" if v is None else escape(str(v), quote=True)


def _fmt(v: float | None, nd: int = 2, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{v:.{nd}f}{unit}"


def _duration(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "–"
    s = round(s)
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {sec:02d} s"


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
svg .invert{fill:#dde8f3}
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

_BADGE: dict[str | None, str] = {
    "Confirmed": "b-conf",
    "Partially Confirmed": "b-part",
    "Not Confirmed": "b-not",
    None: "b-none",
}


def _badge(label: str | None) -> str:
    cls = _BADGE.get(label, "b-none")
    return f'<span class="badge {cls}">{esc(label or "Not assessed")}</span>'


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


def _img_tag(url: str, alt: str) -> str:
    return f'<img src="{url}" alt="{esc(alt)}" loading="lazy">'


class _Images:
    """Loads, draws and embeds the run's images; records problems for the finding."""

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

    def frame(
        self, f: Finding, neighbours: list[tuple[int, Finding]], number: int, problems: list[str]
    ) -> str:
        """The camera-1 frame with the finding's box (and, thin, its neighbours' boxes) as an
        SVG overlay on one shared copy of the frame: a frame with five ROIs is embedded once,
        not five times."""
        ref = self.frame_ref(f.frame, problems)
        if ref is None:
            what = ": " + esc(f.frame) if f.frame else ""
            return f'<div class="missing">camera-1 frame not available{what}</div>'
        sid, w, h = ref
        boxes = [(g.box, str(n), g.label, g.id == f.id) for n, g in neighbours]
        if not any(b[3] for b in boxes):
            boxes.append((f.box, str(number), f.label, True))
        lw = max(w, h) / 320
        fs = max(h / 26, 11.0)
        parts = [
            f'<svg class="frame" viewBox="0 0 {w} {h}" role="img" '
            f'aria-label="camera-1 frame of {esc(f.id)} with its box">',
            f'<use href="#{sid}"/>',
        ]
        for box, tag, label, strong in sorted(boxes, key=lambda b: b[3]):
            x0, y0, x1, y1 = box[0] * w, box[1] * h, box[2] * w, box[3] * h
            col = label_hex(label) if strong else "#ebebeb"
            width = 2 * lw if strong else lw
            if strong:  # a dark halo keeps the box visible on bright and dark walls alike
                parts.append(
                    f'<rect x="{x0:.1f}" y="{y0:.1f}" width="{x1 - x0:.1f}" height="{y1 - y0:.1f}" '
                    f'fill="none" stroke="#000" stroke-opacity=".7" '
                    f'stroke-width="{3 * width:.1f}"/>'
                )
            parts.append(
                f'<rect x="{x0:.1f}" y="{y0:.1f}" width="{x1 - x0:.1f}" height="{y1 - y0:.1f}" '
                f'fill="none" stroke="{col}" stroke-width="{width:.1f}"/>'
            )
            th = fs * 1.25
            ty = y0 - th - width if y0 - th - width > 0 else y1 + width
            tw = fs * (0.65 * len(tag) + 0.6)
            tx = min(max(x0, 0.0), w - tw)
            parts.append(
                f'<rect x="{tx:.1f}" y="{ty:.1f}" width="{tw:.1f}" height="{th:.1f}" '
                f'fill="{label_hex(label) if strong else "#3c3c3c"}"/>'
                f'<text x="{tx + tw / 2:.1f}" y="{ty + fs:.1f}" font-size="{fs:.1f}" '
                f'text-anchor="middle" fill="#fff" font-weight="700">{esc(tag)}</text>'
            )
        parts.append("</svg>")
        return "".join(parts)

    def frame_ref(self, rel: str | None, problems: list[str]) -> tuple[str, int, int] | None:
        """Id and size of the shared, embedded copy of a frame (loaded on first use)."""
        if rel in self.frames:
            sid, w, h, _ = self.frames[rel]
            return sid, w, h
        p = self.path(rel, problems)
        if p is None or rel is None:
            return None
        try:
            img = downscale(load_rgb(p), FRAME_MAX_PX)
        except OSError as exc:
            problems.append(f"frame {rel} could not be read ({exc})")
            return None
        sid = f"frame-{len(self.frames) + 1}"
        self.frames[rel] = (
            sid,
            img.size[0],
            img.size[1],
            data_url(img, quality=FRAME_JPEG_QUALITY),
        )
        return sid, img.size[0], img.size[1]

    def defs(self) -> str:
        """One hidden SVG holding every frame once, for the findings' overlays to <use>."""
        if not self.frames:
            return ""
        images = "".join(
            f'<image id="{sid}" href="{url}" width="{w}" height="{h}"/>'
            for sid, w, h, url in self.frames.values()
        )
        # Zero-size, not display:none: some engines do not paint <use> of hidden content.
        return (
            '<svg width="0" height="0" style="position:absolute" aria-hidden="true">'
            f"<defs>{images}</defs></svg>"
        )

    def closeup(self, rel: str, sha: str | None, problems: list[str]) -> str | None:
        p = self.path(rel, problems)
        if p is None:
            return None
        if sha and sha256_file(p) != sha.lower():
            problems.append(f"close-up {rel}: sha256 differs from findings.json (file changed?)")
        try:
            img = downscale(load_rgb(p), CLOSEUP_MAX_PX)
        except OSError as exc:
            problems.append(f"close-up {rel} could not be read ({exc})")
            return None
        return data_url(img, quality=CLOSEUP_JPEG_QUALITY)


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


def _kind_table(findings: list[Finding]) -> str:
    real = [f for f in findings if f.label != "Not Confirmed"]
    counts = Counter(f.kind for f in real)
    if not counts:
        return '<p class="loc">No confirmed or unassessed findings.</p>'
    top = max(counts.values())
    rows = []
    for k in [k for k in KINDS if k in counts]:
        w = 120 * counts[k] / top
        rows.append(
            f'<tr><td>{esc(k)}</td><td class="n">{counts[k]}</td>'
            f'<td><span class="bar" style="width:{w:.0f}px"></span></td></tr>'
        )
    return (
        '<table><tr><th>kind</th><th class="n">n</th><th></th></tr>'
        + "".join(rows)
        + '</table><p class="loc">Counts exclude findings assessed Not Confirmed. '
        "Kinds are derived "
        "from the description (else the rationale) by a keyword map (culvert_vision.core.kinds)."
        "</p>"
    )


def _label_table(findings: list[Finding]) -> str:
    counts: Counter[str | None] = Counter(f.label for f in findings)
    rows = [
        f'<tr><td>{_badge(lab)}</td><td class="n">{counts.get(lab, 0)}</td></tr>'
        for lab in (*LABELS, None)
        if lab is not None or counts.get(None)
    ]
    return '<table><tr><th>assessment</th><th class="n">n</th></tr>' + "".join(rows) + "</table>"


def _eval_panel(ev: dict[str, Any]) -> str:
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
            f"median {_fmt(loc.get('median'), 2, ' m')}, max {_fmt(loc.get('max'), 2, ' m')}",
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
                f"range {_fmt((q.get('range_m') or {}).get('median'), 2, ' m')}, "
                f"obliquity {_fmt((q.get('obliquity_deg') or {}).get('median'), 0, '°')} (medians)",
            )
        )
    missed = ev.get("missed_defects") or []
    body = "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in rows)
    if missed:
        body += f"<dt>missed defects</dt><dd>{esc(', '.join(missed))}</dd>"
    return (
        '<div class="panel"><h3>Against ground truth (simulation)</h3>'
        f'<dl>{body}</dl><p class="loc">Dashed outlines on the map are the scene\'s true defects. '
        "Full figures: <code>culvert-vision evaluate RUN_DIR --json</code>.</p></div>"
    )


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


def _provenance(f: Finding, times: dict[str, dict[str, float]]) -> str:
    pv = f.provenance
    if pv is None:
        return "–"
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
            esc(v)
            for v in (
                c.backend,
                c.model,
                c.prompt and f"prompt {c.prompt}",
                latency is not None and f"took {latency:.1f} s",
                when is not None and f"answered at t = {_duration(when)}",
            )
            if v
        )
        parts.append(f"{esc(name)}: {bits or '–'}")
    return "<br>".join(parts) or "–"


def render_report(
    run: RunFolder, evaluation: dict[str, Any] | None = None, condition: Any = None
) -> str:
    """The report as HTML text (see the module docstring); ``condition`` (a
    ``culvert_vision.condition.ConditionReport``) adds the condition summary and codes."""
    from culvert_vision.condition import report_html as cond_html

    ff = run.findings
    fl = sorted(ff.findings, key=lambda f: f.sort_key)
    numbers = {f.id: i + 1 for i, f in enumerate(fl)}
    s = ff.summary
    truth = run.truth or {}
    R = (truth.get("culvert") or {}).get("radius_m")
    started = run.started()
    date = started.strftime("%d %b %Y, %H:%M UTC") if started else "date unknown"
    culvert = run.scene or "culvert"
    length = s.length_covered_m
    L = max(
        [length or 0.0, float((truth.get("culvert") or {}).get("length_m") or 0.0)]
        + [f.extent.x_max_m if f.extent else f.x_m or 0.0 for f in fl]
    )
    patches = {f.id: _patch(f, R) for f in fl}
    labels = Counter(f.label for f in fl)
    status = s.status or "unknown"

    out: list[str] = [
        *html_head(f"Culvert inspection report · {culvert} · {run.mission_id}", CSS),
        '<header class="top" id="top">',
        f"<h1>Culvert inspection report: {esc(culvert)}</h1>",
        f'<div class="sub">Mission {esc(run.mission_id)} · {esc(date)} · '
        f"status {esc(status)}</div>",
        "</header><main>",
        '<h2 id="summary">Summary</h2><div class="cards">',
    ]
    diameter = _diameter_m(run)
    cards = [
        ("Culvert", f"Ø {diameter:.2f} <small>m</small>" if diameter else esc(culvert)),
        ("Length covered", f"{_fmt(length, 1)} <small>m</small>" if length is not None else "–"),
        ("Waypoints", esc(s.n_waypoints if s.n_waypoints is not None else "–")),
        ("Findings", str(len(fl))),
        (
            "Confirmed",
            f"{labels.get('Confirmed', 0)} "
            f"<small>+ {labels.get('Partially Confirmed', 0)} partially</small>",
        ),
        ("Not confirmed", str(labels.get("Not Confirmed", 0))),
        (
            "Mission time",
            f'{esc(_duration(s.sim_time_s))} <span class="s">simulated; '
            f"{esc(_duration(s.wall_time_s))} wall clock</span>"
            if run.scene and s.sim_time_s is not None
            else esc(_duration(s.wall_time_s)),
        ),
    ]
    out += [
        f'<div class="card"><div class="k">{esc(k)}</div><div class="v">{v}</div></div>'
        for k, v in cards
    ]
    out.append("</div>")
    if status != "completed":
        out.append(
            f'<p class="warn">The mission did not complete (status: {esc(status)}); '
            "this report shows "
            "what was recorded up to the interruption.</p>"
        )
    out.append('<div class="two">')
    out.append(f'<div class="panel"><h3>By assessment</h3>{_label_table(fl)}</div>')
    out.append(f'<div class="panel"><h3>By kind</h3>{_kind_table(fl)}</div>')
    if evaluation is not None:
        out.append(_eval_panel(evaluation))
    out.append("</div>")
    coded = condition.by_finding() if condition is not None else {}
    if condition is not None:
        out.append(cond_html.summary_html(condition))

    # -- map
    items = [
        MapItem(
            *patch,
            number=str(numbers[f.id]),
            href="#" + f.anchor,
            title=f"{numbers[f.id]}. {f.id}: {f.kind}, {f.label or 'not assessed'}, {_where(f)}",
            label=f.label,
        )
        for f in fl
        if (patch := patches[f.id]) is not None
    ]
    for d in truth.get("defects", []) or []:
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
    out.append('<h2 id="map">Wall map</h2>')
    out.append(
        '<p class="loc">The wall unrolled: distance from the portal across, '
        "clock position (looking "
        "downstream, along +x) down; cut along the invert, crown in the middle. Tap a marker to "
        "jump to its finding.</p>"
    )
    out.append(
        f'<div class="mapwrap">{wall_map_svg(items, L, waypoints_x=_waypoints_x(run))}</div>'
    )
    legend = [
        f'<span><i style="background:{label_hex(lab)}"></i>{esc(lab or "not assessed")}</span>'
        for lab in (*LABELS, None)
    ]
    if truth.get("defects"):
        legend.append('<span><i class="t"></i>true defect (simulation)</span>')
    legend.append("<span>dotted lines: waypoints</span>")
    out.append(f'<div class="legend">{"".join(legend)}</div>')

    # -- index table
    out.append('<h2 id="index">Findings</h2>')
    if not fl:
        out.append('<p class="loc">No regions of interest were proposed in this mission.</p>')
    else:
        out.append(
            '<div class="panel" style="overflow-x:auto"><table><tr><th class="n">#</th><th>id</th>'
            '<th class="n">x (m)</th><th>clock</th><th>size (m)</th><th>kind</th>'
            "<th>assessment</th>"
            "<th>description</th></tr>"
        )
        for f in fl:
            size = f"{f.size_m[0]:.2f} × {f.size_m[1]:.2f}" if f.size_m else "–"
            out.append(
                f'<tr><td class="n">{numbers[f.id]}</td>'
                f'<td class="nw"><a href="#{esc(f.anchor)}">{esc(f.id)}</a></td>'
                f'<td class="n">{_fmt(f.x_m)}</td><td class="nw">{esc(f.clock_text)}</td>'
                f'<td class="nw">{esc(size)}</td><td>'
                f"{esc(f.kind)}</td><td>{_badge(f.label)}</td>"
                f'<td class="text">{esc(f.description or "")}</td></tr>'
            )
        out.append("</table></div>")

    # -- one section per finding
    images = _Images(run)
    times = vlm_times(run.journal)
    by_frame: dict[str | None, list[tuple[int, Finding]]] = {}
    for f in fl:
        by_frame.setdefault(f.frame, []).append((numbers[f.id], f))
    for f in fl:
        n = numbers[f.id]
        problems: list[str] = []
        frame_html = images.frame(f, by_frame.get(f.frame, []) if f.frame else [], n, problems)
        size = (
            f"{f.size_m[0]:.2f} m along × {f.size_m[1]:.2f} m around"
            if f.size_m
            else "size unknown"
        )
        out.append(f'<section class="finding" id="{esc(f.anchor)}">')
        out.append(
            f"<header><h3>{n}. {esc(f.id)}</h3>{_badge(f.label)}"
            f'<span class="chip">{esc(f.kind)}</span>'
            f'<span class="loc">{esc(_where(f))} · {esc(size)}</span>'
            '<a class="toplink" href="#map">back to map</a></header>'
        )
        out.append('<div class="fgrid"><figure>' + frame_html)
        out.append(
            "<figcaption>Camera-1 proposal frame"
            f"{', waypoint ' + esc(f.waypoint) if f.waypoint is not None else ''}"
            f"{' (' + esc(f.frame) + ')' if f.frame else ''}; "
            "the box of this finding is highlighted.</figcaption>"
            "</figure><div>"
        )
        out.append('<h4 style="margin:0 0 2px">Why it was proposed</h4>')
        out.append(f'<blockquote class="text">{esc(f.rationale) or "–"}</blockquote>')
        out.append('<h4 style="margin:0 0 2px">Assessment after re-imaging</h4>')
        out.append(f'<blockquote class="text">{_badge(f.label)} {esc(f.description)}</blockquote>')
        vp = f.viewpoint
        vp_txt = "–"
        if vp is not None:
            vp_txt = (
                f"pan {_fmt(vp.pan_deg, 1, '°')}, tilt {_fmt(vp.tilt_deg, 1, '°')}, "
                f"x {_fmt(vp.x_m, 2, ' m')}"
                if vp.feasible
                else f"unreachable: {vp.reason or 'no reason given'}"
            )
        rows = [
            ("confidence", _fmt(f.confidence, 2)),
            ("follow-up probability", _fmt(f.follow_up_probability, 2)),
            (
                "wall position",
                _where(f)
                + (f" ({f.clock:.2f} h)" if f.clock is not None else "")
                + (
                    f"; spans x {f.extent.x_min_m:.2f}–{f.extent.x_max_m:.2f} m" if f.extent else ""
                ),
            ),
            ("camera-2 view", vp_txt),
        ]
        if f.merged_from:
            rows.append(("merged from", ", ".join(f.merged_from)))
        if evaluation is not None:
            rows.append(("ground truth (sim)", _truth_note(f, evaluation, truth)))
        dl = "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in rows)
        dl += f"<dt>provenance</dt><dd>{_provenance(f, times)}</dd>"
        out.append(f"<dl>{dl}</dl></div></div>")
        out.append(cond_html.finding_html(run.path, coded.get(f.id)))
        shots = []
        for i, c in enumerate(f.closeups, 1):
            url = images.closeup(c.path, c.sha256, problems)
            pose = ", ".join(
                t
                for t in (
                    c.pan_deg is not None and f"pan {c.pan_deg:.1f}°",
                    c.tilt_deg is not None and f"tilt {c.tilt_deg:.1f}°",
                    c.x_m is not None and f"x {c.x_m:.2f} m",
                )
                if t
            )
            inner = (
                _img_tag(url, f"close-up {i} of {f.id}")
                if url
                else f'<div class="missing">close-up missing: {esc(c.path)}</div>'
            )
            shots.append(
                f"<figure>{inner}<figcaption>Close-up {i} "
                f"(camera-2{', ' + esc(pose) if pose else ''})</figcaption></figure>"
            )
        if shots:
            out.append('<div class="closeups">' + "".join(shots) + "</div>")
        elif vp is None or vp.feasible:
            out.append('<p class="loc">No close-up was captured for this finding.</p>')
        warns = list(f.warnings) + problems
        if warns:
            out.append('<ul class="warn">' + "".join(f"<li>{esc(w)}</li>" for w in warns) + "</ul>")
        out.append("</section>")

    notes = list(run.notes)
    gen = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    out.append(
        f"<footer>Generated by culvert-vision {esc(__version__)} on {esc(gen)} "
        f"from {esc(run.path.name)}/"
        "findings.json. Positions: x from the portal along the culvert axis; clock positions "
        "looking along the direction of travel (12 crown, 3 right wall, 6 invert)."
    )
    if notes:
        out.append("<br>Notes: " + "; ".join(esc(n) for n in notes))
    out.append("</footer></main>")
    out.append(images.defs())
    out.append("</body></html>")
    return "\n".join(out)


def write_report(
    run_dir: str | Path,
    *,
    pdf: bool = False,
    condition_config: str | Path | None = None,
    culvert: str | Path | None = None,
) -> Path:
    """Write ``report.html`` and ``findings.csv`` into the run folder from its files, and the
    condition coding's files (``condition.json``, ``condition_elements.csv``,
    ``findings.geojson`` where the culvert has a site); with ``pdf``, also ``report.pdf``
    when a PDF engine (headless Chromium) is installed, else a warning says it was skipped.
    Returns the HTML path. Derived files are replaced atomically (a reader never sees half a
    report); the mission's own records are never touched."""
    from culvert_vision.condition.export import code_run_for_report

    run = read_run(run_dir)
    condition, csv_extra = code_run_for_report(run, condition_config, culvert)
    evaluation = None
    if run.truth is not None:
        from culvert_vision.report.evaluation import evaluate_run

        try:
            evaluation = evaluate_run(run.path, condition)
        except (ValueError, KeyError, TypeError) as exc:
            run.notes.append(f"evaluation against truth.json failed: {exc}")
    html_path = run.layout.report_html
    atomic_write_text(html_path, render_report(run, evaluation, condition))
    write_findings_csv(
        sorted(run.findings.findings, key=lambda f: f.sort_key), run.layout.findings_csv,
        *csv_extra,
    )  # fmt: skip
    if pdf:
        write_pdf(html_path)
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
