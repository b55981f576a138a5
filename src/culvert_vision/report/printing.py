"""The report as an agency files it: ``report --pdf``'s print layout (Letter or A4).

Summary, condition, wall map and coverage first; one compact entry per finding with a
thumbnail of its close-up (or mosaic); the full images and texts in an appendix. Kept blocks
(panels, tables, entries, figures) never break across pages, headings stay with what follows,
and every page carries the mission id and its page number (CSS page-margin boxes, which
Debian's headless Chromium prints). :mod:`culvert_vision.report.pdfcheck` checks a printed
file's pages.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from markupsafe import Markup

from culvert_vision.report.render import ReportPage, render_page, write_pdf

#: Paper sizes report --pdf prints on (CSS page size keywords).
PAPERS: dict[str, str] = {"letter": "letter", "a4": "A4"}

_PRINT_CSS = """
@page{size:@size@;margin:16mm 12mm 15mm 12mm;
@top-left{content:"@title@";font:8pt Arial,sans-serif;color:#5b6676}
@top-right{content:"Mission @mission@";font:8pt Arial,sans-serif;color:#5b6676}
@bottom-left{content:"culvert-vision inspection report · mission @mission@";
font:8pt Arial,sans-serif;color:#5b6676}
@bottom-right{content:"Page " counter(page) " of " counter(pages);font:8pt Arial,sans-serif;
color:#5b6676}}
body{font-size:10pt;line-height:1.35;background:#fff}
main{max-width:none;padding:0}
header.top{padding:8px 12px;-webkit-print-color-adjust:exact;print-color-adjust:exact}
header.top h1{font-size:15pt}
h2{font-size:13pt;margin:12px 0 6px;padding-bottom:3px}
h2,h3,h4,.keepnext{break-after:avoid;page-break-after:avoid}
h4{margin:4px 0 2px;font-size:10pt}
.keep,.panel,figure,table,tr,.cards,.card,.entry,blockquote,.legend{break-inside:avoid;
page-break-inside:avoid}
.keep{position:relative}
.two{grid-template-columns:repeat(2,minmax(0,1fr));gap:6px;margin-top:6px}
h2#condition+.two{display:block}h2#condition+.two>.panel{margin-top:6px}
.panel{overflow:visible!important;padding:6px 10px}
table{font-size:8.5pt}
th,td{padding:2px 5px}
th{font-size:7.5pt}
td.nw{white-space:normal}
.cards{grid-template-columns:repeat(4,minmax(0,1fr));gap:5px}
.card{padding:4px 8px}.card .v{font-size:12pt}
.mapwrap{padding:4px;overflow:visible}
svg.wallmap{max-height:150mm}
.legend{font-size:8pt;gap:8px}
dl{font-size:9pt}
.entry{display:grid;grid-template-columns:36mm minmax(0,1fr);gap:8px;border:1px solid #bbb;
border-radius:6px;padding:5px 8px;margin:5px 0}
.entry .thumb img,.entry .thumb svg{display:block;width:36mm;height:auto;max-height:36mm;
object-fit:contain;background:#fff;border:1px solid var(--line);border-radius:3px}
.entry .cap{font-size:7pt;color:var(--muted)}
.entry .desc{font-size:9pt;margin:2px 0 3px}
.entry dl{font-size:8pt;gap:0 8px}
.entry .warn{margin:2px 0 0;padding-left:14px;font-size:7.5pt}
.appendix{break-before:page;page-break-before:always}
section.app{margin:0 0 8px;border-top:1px solid var(--line)}
section.app h3{font-size:12pt;margin:8px 0 0}
figure.frame{max-width:120mm}
figure.mosaic img{width:auto;max-width:100%;max-height:190mm}
.closeups{grid-template-columns:repeat(2,minmax(0,1fr));gap:8px;margin-top:8px}
.closeups img{max-height:85mm;object-fit:contain}
.fgrid{grid-template-columns:repeat(2,minmax(0,1fr));gap:10px;margin-top:6px}
.fgrid img{max-height:100mm;object-fit:contain}
blockquote{padding:3px 8px}
a{color:inherit;text-decoration:none}
footer{font-size:8pt;margin-top:12px}
.pmk{position:absolute;font-size:2px;line-height:1;color:#fff;white-space:nowrap}
.pmk-a{left:0;top:0}.pmk-b{right:6px;bottom:0}
"""


def css_string(text: str) -> str:
    """``text`` as the inside of a double-quoted CSS string in a ``<style>`` element."""
    t = " ".join(str(text).split())
    return t.replace("\\", "\\\\").replace('"', '\\"').replace("<", "\\3c ")


def print_css(page: ReportPage, paper: str) -> str:
    """The print layout's CSS for ``page`` on ``paper`` (a key of :data:`PAPERS`)."""
    if paper not in PAPERS:
        raise ValueError(f"paper must be one of {sorted(PAPERS)}, got {paper!r}")
    title = f"Culvert inspection report: {page.culvert}"
    return (
        _PRINT_CSS.replace("@size@", PAPERS[paper])
        .replace("@title@", css_string(title))
        .replace("@mission@", css_string(page.mission_id))
    )


def render_print(page: ReportPage, paper: str = "letter", probe: bool = False, **ctx: Any) -> str:
    """The printed report as HTML (``report_print.html.j2``); with ``probe`` every kept block
    carries its position marks (the layout stays the same)."""
    return render_page(
        page,
        template="report_print.html.j2",
        print_css=Markup(print_css(page, paper)),
        probe=probe,
        **ctx,
    )


def write_print_pdf(
    page: ReportPage, out: str | Path, *, paper: str = "letter", probe: bool = False, **ctx: Any
) -> Path | None:
    """Print ``page`` in the print layout to the PDF ``out`` with headless Chromium; None
    (and a warning) when no engine is installed or printing fails."""
    out = Path(out)
    html = out.with_name(f".{out.stem}-print.html")
    html.write_text(render_print(page, paper, probe, **ctx), encoding="utf-8")
    try:
        return write_pdf(html, out)
    finally:
        html.unlink(missing_ok=True)
