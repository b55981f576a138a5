"""The revisit report's opening section, "What changed since <date>": the known defects with
their measurements before and after, the rule that called each, the close-ups side by side
(cropped to their common, aligned part), the new findings, and the condition states that
moved. Built from ``changes.json`` (``culvert_vision.report.changes``)."""

from __future__ import annotations

import json
from html import escape
from pathlib import Path
from typing import Any

from markupsafe import Markup

from culvert_vision.report.images import data_url, downscale, load_rgb
from culvert_vision.runfolder.changes import CHANGES_JSON

THUMB_PX = 220


def _fmt(m: dict[str, Any] | None) -> str:
    if not m:
        return "-"
    out = []
    if m.get("width_mm") is not None:
        out.append(f"width {m['width_mm']:.2f} &plusmn; {m.get('width_unc_mm') or 0:.2f} mm")
    if m.get("length_mm") is not None:
        out.append(f"length {m['length_mm'] / 1000:.2f} m")
    if m.get("area_m2") is not None and m.get("width_mm") is None:
        out.append(f"area {m['area_m2']:.3f} &plusmn; {m.get('area_unc_m2') or 0:.3f} m&sup2;")
    if m.get("condition_state"):
        out.append(f"CS{m['condition_state']}")
    return "<br>".join(out) or "-"


def _deltas(e: dict[str, Any]) -> str:
    units = {"width_mm": "mm", "length_mm": "mm", "area_m2": "m&sup2;"}
    rows = []
    for d in e.get("deltas") or []:
        q = d["quantity"].split("_")[0]
        rel = f" ({d['relative']:+.0%})" if d.get("relative") is not None else ""
        rows.append(f"{q} {d['change']:+.3g} &plusmn; {d['unc']:.2g} {units[d['quantity']]}{rel}")
    return "<br>".join(rows) or "-"


def _pair(before: Path | None, after: Path | None, shift: list[float] | None) -> str:
    """The two close-ups cropped to their overlap (the after image moved by the alignment)."""
    if before is None or after is None or not before.is_file() or not after.is_file():
        return ""
    a, b = load_rgb(before), load_rgb(after)
    du, dv = (round(shift[0]), round(shift[1])) if shift else (0, 0)
    w, h = a.size
    if a.size == b.size and abs(du) < w // 2 and abs(dv) < h // 2:
        a = a.crop((max(0, -du), max(0, -dv), w - max(0, du), h - max(0, dv)))
        b = b.crop((max(0, du), max(0, dv), w - max(0, -du), h - max(0, -dv)))
    imgs = "".join(
        f'<figure><img src="{data_url(downscale(im, THUMB_PX))}" alt="{t}">'
        f"<figcaption>{t}</figcaption></figure>"
        for im, t in ((a, "before"), (b, "after"))
    )
    return f'<div class="pair">{imgs}</div>'


def changes_section(run_dir: str | Path) -> Markup | None:
    """The section's HTML, or None when the run is no revisit (no changes.json)."""
    d = Path(run_dir)
    p = d / CHANGES_JSON
    if not p.is_file():
        return None
    doc = json.loads(p.read_text())
    src = Path(doc["revisited"]["source"])
    reg = doc.get("registration") or {}
    counts = ", ".join(f"{n} {s.replace('_', ' ')}" for s, n in sorted(doc["summary"].items()))
    rows = []
    for e in doc["entries"]:
        b, a = e.get("before") or {}, e.get("after") or {}
        pair = _pair(
            src / b["closeup"] if b.get("closeup") else None,
            d / a["closeup"] if a.get("closeup") else None,
            (e.get("alignment") or {}).get("shift_px"),
        )
        moved = (
            f"<br><b>{escape(e['condition_state_moved'])}</b>"
            if e.get("condition_state_moved")
            else ""
        )
        status = escape(e["status"].replace("_", " "))
        why = "<br>" + escape(e["why"]) if e.get("why") else ""
        pair_ids = f"{escape(e['previous_finding'] or '-')} &rarr; {escape(e['finding'] or '-')}"
        rows.append(
            f"<tr><td>{pair_ids}</td><td>{escape(e.get('kind') or '-')}</td>"
            f"<td><b>{status}</b>{moved}</td><td>{_fmt(b)}</td><td>{_fmt(a)}</td>"
            f'<td>{_deltas(e)}</td><td class="loc">{escape(e["rule"])}{why}</td>'
            f"<td>{pair}</td></tr>"
        )
    unc = reg.get("offset_unc_m")
    reg_line = (
        "odometry not registered against the earlier run"
        if not reg or unc is None
        else f"this run's odometry against the earlier run's: offset {reg['offset_m']:+.3f} "
        f"&plusmn; {unc:.3f} m, scale error {100 * reg['scale_error']:+.2f} % "
        f"({reg['method']}, {reg['used']} of {reg['observations']} camera-1 frames matched)"
    )
    html = (
        '<h2 id="changes">What changed since '
        f"{escape(doc['revisited']['date'] or doc['revisited']['mission'])}</h2>"
        f"<p>Revisit of {escape(doc['revisited']['mission'])}: {escape(counts)}. {reg_line}.</p>"
        "<style>.pair{display:flex;gap:4px}.pair figure{margin:0}.pair img{max-width:"
        f"{THUMB_PX}px;display:block}}.pair figcaption{{font-size:11px;color:#5b6676}}</style>"
        "<table><tr><th>earlier &rarr; now</th><th>kind</th><th>change</th><th>before</th>"
        "<th>after</th><th>after - before</th><th>rule</th><th>close-ups</th></tr>"
        + "".join(rows)
        + "</table>"
    )
    return Markup(html)  # built from escaped values above
