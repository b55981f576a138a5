"""The report's condition parts as data plus small HTML fragments (so a template engine can
take the data and leave the fragments): the summary (element x condition-state table, the
suggested ratings and the rules behind them, PACP quick ratings) and, per finding, its codes,
state and measurements with the measured window of the close-up and a scale bar on it."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path
from typing import Any

from culvert_vision.condition.coding import CodedFinding
from culvert_vision.condition.run import ConditionReport


def _e(v: Any) -> str:
    return html.escape("" if v is None else str(v))


def summary_data(rep: ConditionReport) -> dict[str, Any]:
    """What the summary shows, as plain data."""
    s = rep.summary
    return {
        "elements": [
            {
                "element": q.element,
                "name": q.name,
                "total_m": q.total_m,
                "total_ft": q.total_ft,
                "cs_m": list(q.cs_m),
                "cs_ft": list(q.cs_ft),
            }
            for q in s.elements
        ],
        "nbi": s.nbi.to_json(),
        "nysdot": s.nysdot.to_json(),
        "quick_rating": s.quick_rating,
        "quick_rating_structural": s.quick_rating_structural,
        "quick_rating_om": s.quick_rating_om,
        "config": rep.config.name,
        "sources": rep.config.sources,
        "verify_note": rep.config.verify_note,
        "coded": sum(1 for c in rep.coded if c.pacp),
        "closer_views": [
            c.finding_id
            for c in rep.coded
            if c.measurement is not None and c.measurement.closer_view
        ],
        "notes": list(rep.notes),
    }


def summary_html(rep: ConditionReport) -> str:
    """The condition summary section (an ``<h2>`` and its panels)."""
    d = summary_data(rep)
    rows = []
    for q in d["elements"]:
        cells = "".join(
            f'<td class="n">{m:.1f} <small>m</small><br><small>{ft:.0f} ft</small></td>'
            for m, ft in zip(q["cs_m"], q["cs_ft"], strict=True)
        )
        rows.append(
            f"<tr><td>{q['element']} {_e(q['name'])}</td>{cells}"
            f'<td class="n">{q["total_m"]:.1f} <small>m</small><br>'
            f"<small>{q['total_ft']:.0f} ft</small></td></tr>"
        )
    table = (
        "<table><tr><th>AASHTO element</th><th>CS1 good</th><th>CS2 fair</th><th>CS3 poor</th>"
        "<th>CS4 severe</th><th>total</th></tr>" + "".join(rows) + "</table>"
        if rows
        else '<p class="loc">No element quantities: the culvert\'s sections are unknown.</p>'
    )
    nbi, ny = d["nbi"], d["nysdot"]
    closer = (
        f"<p>Closer view suggested for: {_e(', '.join(d['closer_views']))} "
        "(a crack below the close-up's resolution).</p>"
        if d["closer_views"]
        else ""
    )
    src = "; ".join(f"{_e(v)}" for v in d["sources"].values())
    notes = "".join(f"<li>{_e(n)}</li>" for n in d["notes"])
    return (
        '<h2 id="condition">Condition</h2><div class="two">'
        f'<div class="panel"><h3>Barrel length by condition state</h3>{table}</div>'
        '<div class="panel"><h3>Suggested ratings</h3>'
        f"<p><b>NBI {nbi['rating']}</b> <small>(0-9, SNBI B.C.04)</small>: {_e(nbi['rule'])}</p>"
        f"<p><b>NYSDOT {ny['rating']}</b> <small>(1-7)</small>: {_e(ny['rule'])}</p>"
        f"<p>PACP quick rating {_e(d['quick_rating'])} (structural "
        f"{_e(d['quick_rating_structural'])}, O&amp;M {_e(d['quick_rating_om'])})</p>"
        f"{closer}"
        '<p class="warn">Suggestions for the inspector, not an inspection result. '
        f"{_e(d['verify_note'])}</p>"
        f'<p class="loc">Codes and thresholds: {_e(d["config"])} ({src}).</p>'
        + (f'<ul class="loc">{notes}</ul>' if notes else "")
        + "</div></div>"
    )


def finding_rows(c: CodedFinding) -> list[tuple[str, str]]:
    """(label, text) rows of a finding's codes, state and measurements."""
    rows: list[tuple[str, str]] = []
    if c.pacp:
        rows.append(
            ("PACP", f"{c.pacp}, grade {c.grade}" + (" (continuous)" if c.continuous else ""))
        )
    if c.defect is not None or c.element is not None:
        el = f"{c.element} {c.element_name}" if c.element else "element unknown"
        rows.append(("AASHTO", f"{el}; defect {c.defect} {c.defect_name or ''}".strip()))
    if c.cs is not None:
        rows.append(("condition state", f"{c.state_text}: {c.cs_rule}"))
    m = c.measurement
    if m is not None and m.found:
        if m.width_text:
            rows.append(("crack width", m.width_text))
        if m.length_mm is not None:
            rows.append(
                (
                    "crack length",
                    f"{m.length_mm / 1000:.2f} ± {(m.length_unc_mm or 0) / 1000:.2f} m",
                )
            )
        if m.orientation:
            rows.append(("orientation", m.orientation))
        if m.area_m2 is not None:
            rows.append(("area", f"{m.area_m2:.4f} ± {m.area_unc_m2 or 0:.4f} m²"))
        if m.along_mm is not None and m.around_mm is not None:
            rows.append(
                (
                    "extent",
                    f"{m.along_mm:.0f} mm along × {m.around_mm:.0f} mm around "
                    f"(± {m.size_unc_mm or 0:.0f} mm)"
                    + (", runs off the close-up" if m.truncated else ""),
                )
            )
        rows.append(("resolution", f"{m.gsd_mm:.2f} mm/px"))
    rows.append(
        (
            "kind from",
            {"v2": "the VLM's v2 answer", "text": "keywords of the text"}.get(
                c.kind_source, c.kind_source
            ),
        )
    )
    for n in c.notes:
        rows.append(("note", n))
    return rows


def scale_bar_jpeg(run_dir: Path, c: CodedFinding, width_px: int = 520) -> bytes | None:
    """The measured window of the finding's close-up, downscaled, with a scale bar (a round
    length near a quarter of the width) drawn on it; None without a measurement."""
    from PIL import Image, ImageDraw

    m = c.measurement
    if m is None or m.closeup is None or m.window is None or not (m.gsd_mm > 0):
        return None
    p = run_dir / m.closeup
    if not p.is_file():
        return None
    u0, v0, u1, v1 = m.window
    with Image.open(p) as im:
        crop = im.convert("RGB").crop((u0, v0, u1, v1))
    k = width_px / max(crop.width, 1)
    crop = crop.resize((width_px, max(1, round(crop.height * k))))
    mm_per_px = m.gsd_mm / k
    target = crop.width / 4 * mm_per_px
    bar_mm = max(v for v in (1, 2, 5, 10, 20, 50, 100, 200, 500) if v <= max(target, 1))
    L = bar_mm / mm_per_px
    dr = ImageDraw.Draw(crop)
    x0, y0 = 12, crop.height - 18
    dr.rectangle((x0 - 4, y0 - 16, x0 + L + 60, y0 + 8), fill=(0, 0, 0))
    dr.rectangle((x0, y0, x0 + L, y0 + 4), fill=(255, 255, 255))
    dr.text((x0 + L + 6, y0 - 8), f"{bar_mm} mm", fill=(255, 255, 255))
    buf = io.BytesIO()
    crop.save(buf, format="JPEG", quality=72, optimize=True, progressive=True)
    return buf.getvalue()


def finding_html(run_dir: Path, c: CodedFinding | None) -> str:
    """The condition block of one finding (empty when it was not coded)."""
    if c is None or (c.pacp is None and c.measurement is None and not c.notes):
        return ""
    dl = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in finding_rows(c))
    uri = scale_bar_data_url(run_dir, c)
    fig = ""
    if uri is not None:
        fig = (
            f'<figure><img src="{uri}" alt="measured part of the close-up of {_e(c.finding_id)}">'
            "<figcaption>Measured part of the close-up, with a scale bar.</figcaption></figure>"
        )
    return (
        f'<div class="fgrid condition">{fig}<div><h4 style="margin:0 0 2px">Condition '
        f"{_e(c.state_text)}</h4><dl>{dl}</dl></div></div>"
    )


def summary_page_data(rep: ConditionReport) -> dict[str, Any]:
    """The summary in the shape of the templated report's ``ReportPage.condition``
    (``title``, ``rows`` of (name, value), ``note``), for ``partials/condition_summary``."""
    d = summary_data(rep)
    rows: list[tuple[str, str]] = []
    for q in d["elements"]:
        states = ", ".join(
            f"CS{k + 1} {m:.1f} m ({ft:.0f} ft)"
            for k, (m, ft) in enumerate(zip(q["cs_m"], q["cs_ft"], strict=True))
        )
        rows.append((f"{q['element']} {q['name']}", states))
    rows.append(("NBI 0-9, suggested", f"{d['nbi']['rating']}: {d['nbi']['rule']}"))
    rows.append(("NYSDOT 1-7, suggested", f"{d['nysdot']['rating']}: {d['nysdot']['rule']}"))
    rows.append(
        (
            "PACP quick rating",
            f"{d['quick_rating']} (structural {d['quick_rating_structural']}, "
            f"O&M {d['quick_rating_om']})",
        )
    )
    if d["closer_views"]:
        rows.append(("closer view suggested", ", ".join(d["closer_views"])))
    return {
        "title": "Condition",
        "rows": rows,
        "note": "Suggestions for the inspector, not an inspection result. " + d["verify_note"],
    }


def scale_bar_data_url(run_dir: Path, c: CodedFinding | None) -> str | None:
    """:func:`scale_bar_jpeg` as a data URL (None without a measured close-up)."""
    img = None if c is None else scale_bar_jpeg(run_dir, c)
    return None if img is None else "data:image/jpeg;base64," + base64.b64encode(img).decode()
