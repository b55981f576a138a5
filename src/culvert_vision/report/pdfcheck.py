"""Checks of a printed report on its rendered pages (pdfplumber, the ``dev`` extra).

A report printed with ``probe`` (:func:`culvert_vision.report.printing.write_print_pdf`)
carries two invisible marks in every kept block: ``[[id(`` at its top-left corner and
``)id]]`` at its bottom-right one. A block is whole when both marks are on one page, and
inside the page when both lie within it (a block clipped at the page edge loses its right
mark, or has it past the edge). The page count before the appendix and the running header and
footer (mission id, page number) are read from the same text.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_OPEN = re.compile(r"\[\[([A-Za-z0-9-]+)\(")
_CLOSE = re.compile(r"\)([A-Za-z0-9-]+)\]\]")


@dataclass
class PrintCheck:
    """What the rendered pages show: ``pages`` in all, ``appendix_page`` (1-based, None
    without), each block's (page, x0, top, x1, bottom) of its open and close marks, and the
    problems found (an empty list: the layout holds)."""

    pages: int
    appendix_page: int | None
    blocks: dict[str, dict[str, tuple[int, float, float, float, float]]] = field(
        default_factory=dict
    )
    problems: list[str] = field(default_factory=list)

    @property
    def pages_before_appendix(self) -> int:
        return (self.appendix_page - 1) if self.appendix_page else self.pages


def _marks(words: list[dict[str, Any]], page_no: int, out: PrintCheck, w: float, h: float) -> None:
    for wd in words:
        text = wd["text"]
        for kind, rx in (("open", _OPEN), ("close", _CLOSE)):
            for m in rx.finditer(text):
                bid = m.group(1)
                box = (page_no, float(wd["x0"]), float(wd["top"]), float(wd["x1"]), wd["bottom"])
                seen = out.blocks.setdefault(bid, {})
                if kind in seen:
                    out.problems.append(f"block {bid}: its {kind} mark appears twice")
                seen[kind] = box
                if box[1] < -0.5 or box[3] > w + 0.5 or box[2] < -0.5 or box[4] > h + 0.5:
                    out.problems.append(f"block {bid}: its {kind} mark lies off page {page_no}")


def check_printed_report(pdf: str | Path, mission_id: str) -> PrintCheck:
    """Read a probed printed report and list what breaks the print layout: a block split
    across pages or off the page, a page without the mission id or its page number."""
    import pdfplumber

    with pdfplumber.open(str(pdf)) as doc:
        out = PrintCheck(pages=len(doc.pages), appendix_page=None)
        for i, page in enumerate(doc.pages, 1):
            words = page.extract_words(keep_blank_chars=False, use_text_flow=True)
            _marks(words, i, out, float(page.width), float(page.height))
            text = page.extract_text() or ""
            flat = " ".join(text.split())
            if out.appendix_page is None and "Appendix: images" in flat:
                out.appendix_page = i
            if f"Page {i} of {out.pages}" not in flat:
                out.problems.append(f"page {i}: no 'Page {i} of {out.pages}'")
            if mission_id not in flat:
                out.problems.append(f"page {i}: no mission id {mission_id}")
    for bid, seen in out.blocks.items():
        if set(seen) != {"open", "close"}:
            missing = ({"open", "close"} - set(seen)).pop()
            out.problems.append(f"block {bid}: its {missing} mark is missing (clipped?)")
        elif seen["open"][0] != seen["close"][0]:
            out.problems.append(
                f"block {bid}: split across pages {seen['open'][0]}-{seen['close'][0]}"
            )
    return out
