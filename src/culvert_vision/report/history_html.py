"""The repeat-inspection history as one self-contained HTML page (inline CSS and SVG, no script,
no external resource), in the style of the inspection report whose CSS, badges and unrolled
wall map it reuses. Every text from a run (VLM descriptions, ids, paths) is escaped."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

from culvert_vision import __version__
from culvert_vision.report.history import STATUSES, History, Track, TrackEntry
from culvert_vision.report.images import data_url, downscale, load_rgb
from culvert_vision.report.render import CSS, _badge, _fmt, esc, html_head
from culvert_vision.report.wallmap import MapItem, wall_map_svg
from culvert_vision.runfolder import atomic_write_text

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


def _status(s: str) -> str:
    return f'<span class="st st-{esc(s)}">{esc(s.replace("_", " "))}</span>'


def _anchor(t: Track) -> str:
    return "trk-" + "".join(c if c.isalnum() or c in "-_" else "_" for c in t.id)


THUMB_PX = 280
THUMB_JPEG_QUALITY = 70


def _thumbnail(h: History, e: TrackEntry, problems: list[str]) -> str:
    """The entry's first close-up as a small embedded image, '' when there is none. Paths
    from findings.json must stay inside their run folder."""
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
        url = data_url(downscale(load_rgb(p), THUMB_PX), quality=THUMB_JPEG_QUALITY)
    except OSError as exc:
        problems.append(f"run {e.run + 1}: close-up {f.closeups[0].path} unreadable ({exc})")
        return ""
    return (
        f'<img class="thumb" src="{url}" alt="close-up of {esc(e.finding_id)} in run '
        f'{e.run + 1}" loading="lazy">'
    )


def _map_css(tracks: list[Track]) -> str:
    """Status colours for the map's patches and pins: the shared map colours by assessment
    label, so each track's link (its unique href) gets its status colour here."""
    rules = []
    for t in tracks:
        col = STATUS_HEX.get(t.status, "#1f77b4")
        sel = f'svg.wallmap a[href="#{_anchor(t)}"]'
        rules.append(f"{sel} .roi{{fill:{col};stroke:{col}}}{sel} .pin{{fill:{col}}}")
    return "".join(rules)


def render_history(h: History, *, images: bool = True) -> str:
    """The history page as HTML text; ``images``: each sighting's first close-up as a small
    embedded thumbnail, so progression can be seen side by side."""
    d = h.to_json()
    runs = d["runs"]
    latest = len(runs) - 1
    scene = next((r["scene"] for r in runs if r["scene"]), None) or "culvert"
    dates = [r["started"][:10] for r in runs if r["started"]]
    span = f"{dates[0]} to {dates[-1]}" if dates else "dates unknown"
    last = d["counts"]["latest"]
    out: list[str] = [
        *html_head(f"Culvert inspection history · {scene}", CSS + _EXTRA_CSS + _map_css(h.tracks)),
        '<header class="top" id="top">',
        f"<h1>Inspection history: {esc(scene)}</h1>",
        f'<div class="sub">{len(runs)} runs · {esc(span)} · ordered {esc(d["order"])}</div>',
        "</header><main>",
        '<h2 id="summary">Latest run against the earlier ones</h2><div class="cards">',
    ]
    cards = [
        ("Runs", str(len(runs))),
        ("Tracked defects", str(len(h.tracks))),
        ("New", str(last["new"])),
        ("Grown", str(last["grown"])),
        ("Persisting", str(last["persisting"] + last["reappeared"])),
        ("Shrunk", str(last["shrunk"])),
        ("Resolved", str(last["resolved"])),
        ("Not revisited", str(last["not_revisited"])),
    ]
    out += [
        f'<div class="card"><div class="k">{esc(k)}</div><div class="v">{v}</div></div>'
        for k, v in cards
    ]
    out.append("</div>")
    changed = d["flagged"]["label_changed"]
    if d["flagged"]["new"] or d["flagged"]["grown"] or changed:
        bits = []
        for what, ids in (
            ("new", d["flagged"]["new"]),
            ("grown", d["flagged"]["grown"]),
            ("label changed", changed),
        ):
            if ids:
                links = ", ".join(f'<a href="#trk-{esc(i)}">{esc(i)}</a>' for i in ids)
                bits.append(f"{esc(what)}: {links}")
        out.append(f'<p class="warn">Flagged in the latest run: {"; ".join(bits)}.</p>')

    # -- runs
    out.append('<h2 id="runs">Runs</h2><div class="panel" style="overflow-x:auto"><table>')
    out.append(
        '<tr><th class="n">#</th><th>mission</th><th>started</th><th class="n">findings</th>'
        '<th class="n">images</th><th class="n">x offset (m)</th><th>offset from</th>'
        "<th>statuses</th></tr>"
    )
    for r in runs:
        o = r["offset"]
        spread = f" ± {o['spread_m']:.3f}" if o["spread_m"] is not None else ""
        counts = ", ".join(f"{n} {s.replace('_', ' ')}" for s, n in r["counts"].items() if n)
        imgs = r["images"]
        pairs = f" ({o['pairs']} pairs)" if o["pairs"] else ""
        out.append(
            f'<tr><td class="n">{r["index"] + 1}</td><td class="nw">{esc(r["mission_id"])}</td>'
            f'<td class="nw">{esc(r["started"] or "–")}</td>'
            f'<td class="n">{r["findings"]}</td>'
            f'<td class="n">{imgs["frames"]} + {imgs["closeups"]}</td>'
            f'<td class="n">{_fmt(o["offset_m"], 3)}{esc(spread)}</td>'
            f"<td>{esc(o['method'])}{pairs}</td>"
            f"<td>{esc(counts) or '–'}</td></tr>"
        )
    out.append(
        '</table><p class="loc">Images: camera-1 frames + camera-2 close-ups with a known pose. '
        "x offset: the run's odometry against run 1 (x in this run = x in run 1 + offset), "
        "removed before matching.</p></div>"
    )

    # -- map
    L = max(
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
    out.append('<h2 id="map">Wall map (latest status)</h2>')
    out.append(
        '<p class="loc">The wall unrolled in run 1\'s x: distance from the portal across, clock '
        "position down; cut along the invert, crown in the middle. Each track at its latest "
        "seen patch, coloured by its status in the latest run; dotted lines: the latest run's "
        "waypoints.</p>"
    )
    out.append(f'<div class="mapwrap">{wall_map_svg(items, L, waypoints_x=wps)}</div>')
    legend = [
        f'<span><i style="background:{c}"></i>{esc(s.replace("_", " "))}</span>'
        for s, c in STATUS_HEX.items()
    ]
    out.append(f'<div class="legend">{"".join(legend)}</div>')

    # -- tracks
    problems: list[str] = []
    out.append('<h2 id="tracks">Tracked defects</h2>')
    if not h.tracks:
        out.append('<p class="loc">No findings in any run.</p>')
    else:
        head = "".join(f"<th>run {k + 1}</th>" for k in range(len(runs)))
        out.append(
            '<div class="panel" style="overflow-x:auto"><table><tr><th>track</th>'
            f'<th class="n">x (m)</th><th>clock</th><th>kind</th>{head}'
            "<th>label changes</th><th>latest description</th></tr>"
        )
        for t in h.tracks:
            seen = t.last_seen
            cells = []
            by_run = {e.run: e for e in t.entries}
            for k in range(len(runs)):
                e = by_run.get(k)
                if e is None:
                    cells.append('<td class="run"></td>')
                    continue
                if e.finding_id is not None:
                    extra = (" + " + ", ".join(e.also)) if e.also else ""
                    size = f"{_fmt(e.area_m2, 3)} m²"
                    if e.area_ratio is not None:
                        size += f" (× {e.area_ratio:.2f})"
                    detail = (
                        f"{esc(e.finding_id)}{esc(extra)} {_badge(e.label)}"
                        f'<br><span class="loc">{esc(size)}</span>'
                        + (_thumbnail(h, e, problems) if images else "")
                    )
                else:
                    cov = f"{100 * (e.coverage or 0.0):.0f} % imaged"
                    where = f" by {e.covered_by}" if e.covered_by else ""
                    detail = f'<span class="loc">{esc(cov + where)}</span>'
                cells.append(f'<td class="run">{_status(e.status)}<br>{detail}</td>')
            changes = "<br>".join(
                f"run {c['run'] + 1}: {esc(c['from'] or 'not assessed')} → "
                f"{esc(c['to'] or 'not assessed')}"
                for c in t.label_changes
            )
            out.append(
                f'<tr id="{_anchor(t)}"><td class="nw"><b>{esc(t.id)}</b></td>'
                f'<td class="n">{_fmt(t.patch.centre[0])}</td>'
                f'<td class="nw">{esc(seen.clock_label if seen else "") or "–"}</td>'
                f"<td>{esc(seen.kind if seen else '–')}</td>{''.join(cells)}"
                f"<td>{changes or '–'}</td>"
                f'<td class="text">{esc(seen.description if seen else "")}</td></tr>'
            )
        out.append("</table></div>")
    gen = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    notes = (
        list(h.notes)
        + [f"run {k + 1}: {n}" for k, r in enumerate(h.runs) for n in r.notes]
        + problems
    )
    out.append(
        f"<footer>Generated by culvert-vision {esc(__version__)} on {esc(gen)}. Matching: wall "
        "patches overlap (IoU ≥ 0.1 or a centre inside, wrap-aware at the crown) after the x "
        "offset is removed; grown / shrunk: area changed by more than a factor "
        f"{h.config.growth_ratio:g}; resolved: not found where this run's images covered at "
        f"least {100 * h.config.coverage_min:.0f} % of the patch."
    )
    if notes:
        out.append("<br>Notes: " + "; ".join(esc(n) for n in notes))
    out.append("</footer></main></body></html>")
    return "\n".join(out)


def write_history_html(h: History, path: str | Path, *, images: bool = True) -> Path:
    """Write the page atomically (a reader never sees half of it)."""
    p = Path(path)
    atomic_write_text(p, render_history(h, images=images))
    return p


__all__ = ["STATUSES", "STATUS_HEX", "render_history", "write_history_html"]
