"""The rig study's outputs: ``study.json`` (everything), ``study.csv`` (one row per design and
culvert, the design's parameters included) and ``study.html`` (the Pareto fronts as
matplotlib plots, the best design for the target, the comparison with the paper's rig, the
per-design table)."""

from __future__ import annotations

import base64
import io
import json
from html import escape
from pathlib import Path
from typing import Any

from culvert_vision.study.run import write_table

PARAMS = (
    "mount_height_m",
    "mount_lateral_m",
    "pan_limit_deg",
    "tilt_limit_deg",
    "lens",
    "camera1_hfov_deg",
    "settle_s",
    "speed_m_s",
)


def _flat_design(d: dict[str, Any]) -> dict[str, Any]:
    out = {k: d[k] for k in PARAMS if k in d}
    lens = d.get("lens") or {}
    out["lens"] = lens.get("name") or f"{lens.get('focal_mm')} mm/{lens.get('pixel_um')} um"
    out["focal_mm"] = lens.get("focal_mm")
    return out


def _plot(per: list[dict[str, Any]], front: list[str], xk: str, yk: str, xl: str, yl: str) -> str:
    """A scatter of the designs with the front drawn through, as a PNG data URL."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    pts = [(r[xk], r[yk], r) for r in per if r.get(xk) is not None and r.get(yk) is not None]
    ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=14, c="#9aa5b4", label="designs")
    fr = sorted((p for p in pts if p[2]["design"] in front), key=lambda p: p[0])
    ax.plot([p[0] for p in fr], [p[1] for p in fr], "-o", c="#2a6fb0", ms=5, label="Pareto front")
    for p in pts:
        if p[2]["paper"]:
            ax.scatter([p[0]], [p[1]], s=90, marker="*", c="#d9534f", zorder=5, label="paper's rig")
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def study_html(doc: dict[str, Any]) -> str:
    per = doc["per_design"]
    cfg = doc["config"]
    t = cfg["target"]
    p1 = _plot(
        per,
        doc["pareto"]["resolution_vs_time"],
        "field_time_s",
        "defect_res_median_mm",
        "field time per scene (s)",
        "median close-up resolution on defects (mm/px)",
    )
    p2 = _plot(
        per,
        doc["pareto"]["coverage_vs_time"],
        "field_time_s",
        "reachable_share",
        "field time per scene (s)",
        f"wall share camera-2 reaches at <= {t['mm_per_px']:g} mm/px",
    )
    best = doc["best"]
    cols = [
        "design",
        *PARAMS,
        "reachable_share",
        "defect_res_median_mm",
        "defect_obl_median_deg",
        "tiles_per_defect",
        "closeups_per_m",
        "field_time_s",
        "camera1_share_5mm",
    ]
    head = "".join(f"<th>{escape(c)}</th>" for c in cols)
    body = []
    on_front = set(doc["pareto"]["resolution_vs_time"]) | set(doc["pareto"]["coverage_vs_time"])
    for r in sorted(per, key=lambda r: r["design"]):
        cls = ' class="front"' if r["design"] in on_front else ""
        body.append(
            f"<tr{cls}>" + "".join(f"<td>{escape(_fmt(r.get(c)))}</td>" for c in cols) + "</tr>"
        )
    fig = best.get("figures") or {}
    return f"""<!doctype html><html><head><meta charset="utf-8">
<title>Rig study · {escape(cfg["name"])}</title>
<style>body{{font-family:system-ui,sans-serif;margin:24px;color:#1d2733}}
table{{border-collapse:collapse;font-size:12px}}td,th{{border:1px solid #d5dbe3;padding:2px 6px}}
tr.front td{{background:#eef5fc}}.plots img{{max-width:48%;margin-right:1%}}</style></head><body>
<h1>Rig study · {escape(cfg["name"])}</h1>
<p>{doc["jobs"]["done"]} of {doc["jobs"]["total"]} jobs; {len(per)} designs over diameters
{escape(", ".join(f"{d:g} m" for d in cfg["diameters_m"]))}, {cfg["scenes_per_diameter"]} generated
scene(s) each, planned with the real planner (tiles included)
and timed by the simulator's model.</p>
<h2>Best design for the target</h2>
<p>Target: camera-2 reaches {t["min_reachable_share"]:.0%} of the wall at &le; {
        t["mm_per_px"]:g} mm/px.
<b>{escape(str(best.get("design")))}</b>: {escape(best.get("why", ""))}
(reachable {_fmt(fig.get("reachable_share"))}, field time {_fmt(fig.get("field_time_s"))} s).</p>
<h2>Against the paper's rig</h2><p>{escape(doc["paper"]["text"])}{
        (": " + escape(", ".join(doc["paper"]["better"]))) if doc["paper"]["better"] else ""
    }.
The paper's rig is {"on" if doc["paper"]["design"] in on_front else "not on"} a Pareto front.</p>
<h2>Pareto fronts</h2><div class="plots"><img alt="resolution against field time" src="{p1}">
<img alt="coverage against field time" src="{p2}"></div>
<h2>Designs (means over the culverts; blue: on a front)</h2>
<div style="overflow-x:auto"><table><tr>{head}</tr>{"".join(body)}</table></div>
</body></html>"""


def write_outputs(doc: dict[str, Any], out: Path) -> None:
    """study.json, study.csv and study.html into ``out``."""
    (out / "study.json").write_text(json.dumps(doc, indent=1, sort_keys=True), encoding="utf-8")
    designs = doc["designs"]
    write_table(
        ({**r, **_flat_design(designs[r["design"]])} for r in doc["rows"]), out / "study.csv"
    )
    (out / "study.html").write_text(study_html(doc), encoding="utf-8")
