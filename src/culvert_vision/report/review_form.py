"""A self-contained HTML review form for a run: per scene the proposal frame with its numbered
boxes, one question a row (the same rows as the CSV sheet), and a button that saves the answers
as a review-sheet CSV (no server, works offline). All run text is escaped; the form's own small
script reads the questions from data attributes, never from text pasted into code."""

from __future__ import annotations

from collections import defaultdict
from html import escape
from pathlib import Path

from culvert_vision.report.findings import Finding
from culvert_vision.report.images import LABEL_RGB, data_url, downscale, draw_boxes, load_rgb
from culvert_vision.report.review import SHEET_COLUMNS, scene_of, sheet_rows
from culvert_vision.runfolder import RunFolder, atomic_write_text

_JS = """
(function(){
var COLS=%s;
function cell(s){s=String(s==null?'':s);if(/^[=+\\-@]/.test(s)&&isNaN(Number(s)))s="'"+s;
return /[",\\r\\n]/.test(s)?'"'+s.replace(/"/g,'""')+'"':s}
document.getElementById('save').addEventListener('click',function(){
var rev=document.getElementById('reviewer').value.trim(),
grp=document.getElementById('group').value.trim();
if(!grp){alert('Please enter your reviewer group (e.g. NAE or SME).');return}
var lines=[COLS.join(',')],open=0;
document.querySelectorAll('[data-item]').forEach(function(q){
var c=q.querySelector('input:checked');if(!c)open++;var d=q.dataset;
lines.push([rev,grp,d.mission,d.scene,d.item,d.roi,d.x,d.clock,d.text,
c?c.value:''].map(cell).join(','))});
if(open&&!confirm(open+' question(s) unanswered. Save anyway?'))return;
var b=new Blob([lines.join('\\r\\n')+'\\r\\n'],{type:'text/csv'}),a=document.createElement('a');
a.href=URL.createObjectURL(b);a.download='review-'+(rev||'reviewer').replace(/[^A-Za-z0-9_-]/g,
'_')+'.csv';
document.body.appendChild(a);a.click();a.remove()})})();
"""

_CSS = """
body{font:15px/1.5 -apple-system,"Segoe UI",Roboto,Arial,sans-serif;color:#1d2430;
background:#f5f7fa;margin:0}
header{background:#1f4e79;color:#fff;padding:16px 24px}header h1{margin:0;font-size:21px}
main{max-width:1000px;margin:0 auto;padding:14px 18px 60px}
.who{background:#fff;border:1px solid #d9dee6;border-radius:8px;padding:10px 14px;margin:12px 0}
.who input{font:inherit;padding:4px 8px;margin-right:16px}
section{background:#fff;border:1px solid #d9dee6;border-radius:8px;padding:12px 16px;
margin:16px 0}
section img{width:100%;height:auto;border-radius:6px}
.q{border-top:1px solid #e5e9ef;padding:8px 0}.q .t{white-space:pre-wrap;overflow-wrap:anywhere}
.q label{margin-right:18px;white-space:nowrap}.q .k{color:#5b6676;font-size:13px}
button{font:inherit;font-weight:600;background:#1f4e79;color:#fff;border:0;border-radius:6px;
padding:10px 18px}
.bar{position:sticky;bottom:0;background:#f5f7fa;padding:10px 0;border-top:1px solid #d9dee6}
"""


def _choices(name: str, item: str) -> str:
    opts = (
        (("3", "3 good"), ("2", "2 fair"), ("1", "1 poor"))
        if item == "description"
        else (
            ("yes", "yes"),
            ("no", "no"),
        )
    )
    return "".join(
        f'<label><input type="radio" name="{name}" value="{v}"> {escape(t)}</label>'
        for v, t in opts
    )


def render_review_form(run: RunFolder) -> str:
    ff = run.findings
    rows = sheet_rows(ff)
    numbers: dict[str, int] = {}
    frames: dict[str, str | None] = {}
    by_scene: dict[str, list[Finding]] = defaultdict(list)
    for f in sorted(ff.findings, key=lambda f: f.sort_key):
        s = scene_of(f)
        by_scene[s].append(f)
        numbers[f.id] = len(by_scene[s])
        frames.setdefault(s, f.frame)
    prompts = {
        "roi": "Do you agree with the reasoning for proposing this region?",
        "scene": "Were significant defects missed in this scene?",
        "description": "How good is this one-line description of the defect? (3 best)",
    }
    out = [
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>Review sheet · {escape(run.mission_id)}</title><style>{_CSS}</style></head><body>",
        f"<header><h1>Review: {escape(run.scene or 'culvert')} · "
        f"mission {escape(run.mission_id)}</h1></header><main>",
        "<p>For each scene (one camera view) judge each proposed region's reasoning, say whether "
        "significant defects were missed, and score each defect description from 1 to 3. Then "
        "press <b>Save answers as CSV</b> and send the file to the inspection lead.</p>",
        '<div class="who"><label>Your name <input id="reviewer"></label>'
        '<label>Group <input id="group" list="groups" placeholder="NAE or SME"></label>'
        '<datalist id="groups"><option value="NAE"><option value="SME"></datalist></div>',
    ]
    current = None
    for i, r in enumerate(rows):
        s = r["scene"]
        if s != current:
            if current is not None:
                out.append("</section>")
            current = s
            out.append(f"<section><h2>Scene {escape(s)}</h2>")
            rel = frames.get(s)
            p = run.resolve(rel) if rel else None
            if p is not None and p.is_file():
                try:
                    img = downscale(load_rgb(p), 900)
                    boxes = [
                        (f.box, str(numbers[f.id]), LABEL_RGB[None], True) for f in by_scene[s]
                    ]
                    out.append(
                        f'<img src="{data_url(draw_boxes(img, boxes))}" alt="scene {escape(s)}">'
                    )
                except OSError:
                    out.append(f"<p>(frame {escape(rel or '')} unreadable)</p>")
        tag = f"Region {numbers[r['roi_id']]} ({r['roi_id']})" if r["roi_id"] else "Scene"
        data = " ".join(
            f'data-{k}="{escape(r[src], quote=True)}"'
            for k, src in (
                ("mission", "mission"),
                ("scene", "scene"),
                ("item", "item"),
                ("roi", "roi_id"),
                ("x", "x_m"),
                ("clock", "clock"),
                ("text", "text"),
            )
        )
        text = "" if r["item"] == "scene" else f'<div class="t">{escape(r["text"])}</div>'
        out.append(
            f'<div class="q" {data}>'
            f'<div class="k">{escape(tag)}: {escape(prompts[r["item"]])}</div>'
            f"{text}{_choices(f'q{i}', r['item'])}</div>"
        )
    if current is not None:
        out.append("</section>")
    if not rows:
        out.append("<p>This run has no findings to review.</p>")
    cols = "[" + ",".join(f'"{c}"' for c in SHEET_COLUMNS) + "]"
    out.append(
        '<div class="bar"><button id="save" type="button">Save answers as CSV</button></div>'
    )
    out.append(f"</main><script>{_JS % cols}</script></body></html>")
    return "\n".join(out)


def write_review_form(run: RunFolder, path: str | Path) -> Path:
    p = Path(path)
    atomic_write_text(p, render_review_form(run))
    return p
