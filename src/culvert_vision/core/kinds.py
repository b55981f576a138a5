"""Keyword kinds for counts by kind: a transparent keyword map over free text.

A VLM names defects in open vocabulary ("orange staining along the seam", "hairline cracking").
Reports and the evaluation need a small closed set to count by, so the text is mapped to one
of :data:`KEYWORD_KINDS` by the keywords below. The rule is deliberately simple so an inspector
can predict it: the keyword that occurs *earliest* in the text wins (inspectors and VLMs name
the defect first and its context after: "rust staining at the joint" is rust, "joint offset
with rust" is a joint); ties at the same position go to the order of :data:`KEYWORD_KINDS`.
Text with no keyword is ``"other"``. Matching is case-insensitive on word starts, so
"cracking" and "cracks" match "crack" but "racks" does not. (The defect vocabulary that
findings are coded in is ``core.defects``; each of its rows names the keyword kind it refines.)
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import Literal

#: What a defect may show beyond its dimensions, deciding its condition state: a scene's truth
#: and a v2 answer name the same ones (``condition.vocabulary.OBSERVATIONS``).
Observation = Literal[
    "rebar_visible",
    "rebar_section_loss",
    "active_water",
    "section_loss",
    "perforation",
    "heavy_build_up",
    "rust_in_deposit",
    "displaced_stone",
    "missing_stone",
    "soil_visible",
    "structural_review",
]

#: The keyword kinds, in tie-break order: a small set to count free text by (not the defect
#: vocabulary of ``core.defects``, whose rows name the keyword kind they fall back from).
KEYWORD_KINDS: tuple[str, ...] = (
    "rust",
    "corrosion",
    "crack",
    "spall",
    "seepage",
    "efflorescence",
    "joint",
    "debris",
    "deformation",
    "other",
)

#: Keyword stems per kind (matched at the start of a word, case-insensitive).
KIND_KEYWORDS: dict[str, tuple[str, ...]] = {
    "rust": ("rust", "oxid", "orange stain", "brown stain"),
    "corrosion": ("corro", "section loss", "perforat", "pitting", "holed"),
    "crack": ("crack", "fissur", "fractur", "microcrack", "micro-crack", "craz"),
    "spall": ("spall", "delaminat", "pop-out", "popout", "exposed rebar", "exposed reinforc"),
    "seepage": (
        "seep",
        "wet",
        "leak",
        "damp",
        "moist",
        "infiltrat",
        "water stain",
        "dark stain",
        "pooling",
        "ponding",
        "drip",
    ),
    "efflorescence": (
        "effloresc",
        "scaling",
        "mineral",
        "calcite",
        "calcium",
        "white deposit",
        "encrust",
        "stalactit",
    ),
    "joint": ("joint", "seam", "junction", "gap", "offset", "separation", "misalign"),
    "debris": ("debris", "ice", "sediment", "blockage", "obstruct", "silt", "branch", "trash"),
    "deformation": ("deform", "dent", "buckl", "ovali", "sag", "distort", "bulg", "collaps"),
}

_PATTERNS: list[tuple[int, str, re.Pattern[str]]] = [
    (rank, kind, re.compile(r"(?<![a-z])" + re.escape(kw)))
    for rank, kind in enumerate(KEYWORD_KINDS)
    for kw in KIND_KEYWORDS.get(kind, ())
]


def kind_of_text(text: str | None) -> str:
    """The defect kind named earliest in ``text`` (see the module docstring); ``"other"``
    when no keyword occurs or the text is empty."""
    if not text:
        return "other"
    low = text.lower().replace("_", " ")
    best: tuple[int, int] | None = None
    best_kind = "other"
    for rank, kind, pat in _PATTERNS:
        m = pat.search(low)
        if m is None:
            continue
        key = (m.start(), rank)
        if best is None or key < best:
            best, best_kind = key, kind
    return best_kind


def kind_of(texts: Iterable[str | None]) -> str:
    """The kind of the first text that names one (e.g. assessment description, then the
    proposal's rationale); ``"other"`` when none does."""
    for t in texts:
        k = kind_of_text(t)
        if k != "other":
            return k
    return "other"
