"""The repeat-inspection history as one self-contained HTML page (inline CSS and SVG, no script,
no external resource), in the style of the inspection report whose CSS, badges and unrolled
wall map it reuses: named stages build the page's data, ``templates/history.html.j2`` renders
it with the report's autoescaping, so every text from a run (VLM descriptions, ids, paths) is
escaped the one way."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from culvert_vision import __version__
from culvert_vision.report.history import STATUSES, History, Track, TrackEntry
from culvert_vision.report.images import data_url, downscale, load_rgb
from culvert_vision.report.render import CSS, Card, LegendEntry, _markup
from culvert_vision.report.templating import fmt, make_environment
from culvert_vision.report.wallmap import MapItem, wall_map_svg
from culvert_vision.runfolder import atomic_write_text

if TYPE_CHECKING:
    import jinja2
    from markupsafe import Markup

#: Colour of each status on the map and in the table.
STATUS_HEX: dict[str, str] = {
    "baseline": "#5b6676",
    "new": "#7b2cbf",
    "persisting": "#1f77b4",
    "grown": "#c82828",
    "shrunk": "#2a9d8f",
    "reappeared": "#e68a14",
    "resolved": "#2e7d32",
    "not_revisited": "#9aa5b4",
}

_EXTRA_CSS = (
    ".st{display:inline-block;padding:1px 8px;border-radius:11px;font-size:12px;"
    "font-weight:600;color:#fff;white-space:nowrap}"
    + "".join(f".st-{s}{{background:{c}}}" for s, c in STATUS_HEX.items())
    + "td.run{min-width:150px}td.run .loc{font-size:12px}"
    + "img.thumb{display:block;width:140px;height:auto;margin-top:4px;border-radius:4px;"
    "border:1px solid var(--line);background:#111}"
)


def _anchor(t: Track) -> str:
    return "trk-" + "".join(c if c.isalnum() or c in "-_" else "_" for c in t.id)


THUMB_PX = 280
THUMB_JPEG_QUALITY = 70


def _thumbnail(h: History, e: TrackEntry, problems: list[str]) -> str:
    """The entry's first close-up as a small embedded image (a data URL), '' when there is
    none. Paths from findings.json must stay inside their run folder."""
    run = h.runs[e.run]
    f = next((f for f in run.findings if f.id == e.finding_id), None)
    if f is None or not f.closeups or run.path is None:
        return ""
    root = Path(run.path).resolve()
    p = (root / f.closeups[0].path).resolve()
    try:
        p.relative_to(root)
    except ValueError:
        problems.append(f"run {e.run + 1}: close-up path {f.closeups[0].path!r} leaves the run")
        return ""
    if not p.is_file():
        return ""
    try:
        return data_url(downscale(load_rgb(p), THUMB_PX), quality=THUMB_JPEG_QUALITY)
    except OSError as exc:
        problems.append(f"run {e.run + 1}: close-up {f.closeups[0].path} unreadable ({exc})")
        return ""


def _map_css(tracks: list[Track]) -> str:
    """Status colours for the map's patches and pins: the shared map colours by assessment
    label, so each track's link (its unique href) gets its status colour here."""
    rules = []
    for t in tracks:
        col = STATUS_HEX.get(t.status, "#1f77b4")
        sel = f'svg.wallmap a[href="#{_anchor(t)}"]'
        rules.append(f"{sel} .roi{{fill:{col};stroke:{col}}}{sel} .pin{{fill:{col}}}")
    return "".join(rules)


@dataclass(frozen=True)
class RunRow:
    number: int
    mission_id: str
    started: str
    findings: int
    images: str
    offset: str
    method: str
    counts: str


@dataclass(frozen=True)
class Sighting:
    """A track in one run: its status and either the finding seen or the coverage."""

    status: str
    finding_id: str | None
    also: str
    label: str | None
    size: str
    coverage: str
    thumbnail: str  # data URL, '' for none
    thumb_alt: str


@dataclass(frozen=True)
class TrackRow:
    id: str
    anchor: str
    x: str
    clock: str
    kind: str
    cells: list[Sighting | None]
    changes: list[tuple[int, str, str]]
    description: str


@dataclass
class HistoryPage:
    scene: str
    n_runs: int
    span: str
    order: str
    cards: list[Card]
    flagged: list[tuple[str, list[str]]]
    runs: list[RunRow]
    wall_map: Markup
    legend: list[LegendEntry]
    tracks: list[TrackRow]
    version: str
    generated: str
    growth_ratio: float
    coverage_pct: float
    notes: list[str] = field(default_factory=list)


def history_cards(h: History, last: dict[str, int]) -> list[Card]:
    return [
        Card("Runs", str(len(h.runs))),
        Card("Tracked defects", str(len(h.tracks))),
        Card("New", str(last["new"])),
        Card("Grown", str(last["grown"])),
        Card("Persisting", str(last["persisting"] + last["reappeared"])),
        Card("Shrunk", str(last["shrunk"])),
        Card("Resolved", str(last["resolved"])),
        Card("Not revisited", str(last["not_revisited"])),
    ]


def run_rows(runs: list[dict[str, Any]]) -> list[RunRow]:
    out = []
    for r in runs:
        o = r["offset"]
        spread = f" ± {o['spread_m']:.3f}" if o["spread_m"] is not None else ""
        imgs = r["images"]
        out.append(
            RunRow(
                number=r["index"] + 1,
                mission_id=r["mission_id"],
                started=r["started"] or "–",
                findings=r["findings"],
                images=f"{imgs['frames']} + {imgs['closeups']}",
                offset=f"{fmt(o['offset_m'], 3)}{spread}",
                method=str(o["method"]) + (f" ({o['pairs']} pairs)" if o["pairs"] else ""),
                counts=", ".join(
                    f"{n} {st.replace('_', ' ')}" for st, n in r["counts"].items() if n
                )
                or "–",
            )
        )
    return out


def history_map(h: History) -> Markup:
    """The unrolled wall with every track at its latest seen patch (the report's map)."""
    latest = len(h.runs) - 1
    length = max(
        [10.0]
        + [t.patch.x_max + 1.0 for t in h.tracks]
        + [
            float(v.T_S_C[0, 3]) - h.offsets[k].offset_m
            for k, r in enumerate(h.runs)
            for v in r.views
            if v.kind == "frame"
        ]
    )
    wps = sorted(
        float(v.T_S_C[0, 3]) - h.offsets[latest].offset_m
        for v in h.runs[latest].views
        if v.kind == "frame"
    )
    items = []
    for t in h.tracks:
        seen = t.last_seen
        items.append(
            MapItem(
                t.patch.x_min,
                t.patch.x_max,
                t.patch.a_start,
                t.patch.a_end,
                number=t.id.lstrip("T").lstrip("0") or "0",
                href="#" + _anchor(t),
                title=f"{t.id}: {t.status.replace('_', ' ')}"
                + (f", {seen.kind}, {seen.label or 'not assessed'}" if seen else ""),
            )
        )
    return _markup(wall_map_svg(items, length, waypoints_x=wps))


def sighting(h: History, e: TrackEntry, images: bool, problems: list[str]) -> Sighting:
    if e.finding_id is not None:
        size = f"{fmt(e.area_m2, 3)} m²"
        if e.area_ratio is not None:
            size += f" (× {e.area_ratio:.2f})"
        return Sighting(
            status=e.status,
            finding_id=e.finding_id,
            also=(" + " + ", ".join(e.also)) if e.also else "",
            label=e.label,
            size=size,
            coverage="",
            thumbnail=_thumbnail(h, e, problems) if images else "",
            thumb_alt=f"close-up of {e.finding_id} in run {e.run + 1}",
        )
    where = f" by {e.covered_by}" if e.covered_by else ""
    return Sighting(
        status=e.status,
        finding_id=None,
        also="",
        label=None,
        size="",
        coverage=f"{100 * (e.coverage or 0.0):.0f} % imaged{where}",
        thumbnail="",
        thumb_alt="",
    )


def track_rows(h: History, images: bool, problems: list[str]) -> list[TrackRow]:
    out = []
    for t in h.tracks:
        seen = t.last_seen
        by_run = {e.run: e for e in t.entries}
        cells = [
            sighting(h, by_run[k], images, problems) if k in by_run else None
            for k in range(len(h.runs))
        ]
        out.append(
            TrackRow(
                id=t.id,
                anchor=_anchor(t),
                x=fmt(t.patch.centre[0]),
                clock=(seen.clock_label if seen else "") or "–",
                kind=(seen.kind if seen else None) or "–",
                cells=cells,
                changes=[
                    (c["run"] + 1, c["from"] or "not assessed", c["to"] or "not assessed")
                    for c in t.label_changes
                ],
                description=(seen.description if seen else "") or "",
            )
        )
    return out


def build_history_page(h: History, *, images: bool = True) -> HistoryPage:
    """The history page's data (the stages above, in page order)."""
    d = h.to_json()
    runs = d["runs"]
    dates = [r["started"][:10] for r in runs if r["started"]]
    problems: list[str] = []
    tracks = track_rows(h, images, problems)
    flagged = [
        (what, list(ids))
        for what, ids in (
            ("new", d["flagged"]["new"]),
            ("grown", d["flagged"]["grown"]),
            ("label changed", d["flagged"]["label_changed"]),
        )
        if ids
    ]
    return HistoryPage(
        scene=next((r["scene"] for r in runs if r["scene"]), None) or "culvert",
        n_runs=len(runs),
        span=f"{dates[0]} to {dates[-1]}" if dates else "dates unknown",
        order=str(d["order"]),
        cards=history_cards(h, d["counts"]["latest"]),
        flagged=flagged,
        runs=run_rows(runs),
        wall_map=history_map(h),
        legend=[LegendEntry(c, st.replace("_", " ")) for st, c in STATUS_HEX.items()],
        tracks=tracks,
        version=__version__,
        generated=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        growth_ratio=h.config.growth_ratio,
        coverage_pct=100 * h.config.coverage_min,
        notes=list(h.notes)
        + [f"run {k + 1}: {n}" for k, r in enumerate(h.runs) for n in r.notes]
        + problems,
    )


def render_history(
    h: History, *, images: bool = True, env: jinja2.Environment | None = None
) -> str:
    """The history page as HTML text; ``images``: each sighting's first close-up as a small
    embedded thumbnail, so progression can be seen side by side."""
    page = build_history_page(h, images=images)
    env = env or make_environment()
    css = _markup(CSS + _EXTRA_CSS + _map_css(h.tracks))
    return env.get_template("history.html.j2").render(
        page=page, css=css, title=f"Culvert inspection history · {page.scene}"
    )


def write_history_html(h: History, path: str | Path, *, images: bool = True) -> Path:
    """Write the page atomically (a reader never sees half of it)."""
    p = Path(path)
    atomic_write_text(p, render_history(h, images=images))
    return p


__all__ = ["STATUSES", "STATUS_HEX", "render_history", "write_history_html"]
