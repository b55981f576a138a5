"""How a finding's kind in the closed defect vocabulary (``core.defects``) is decided.

A v2 assessment names its kind from :data:`KINDS` and the observations (:data:`OBSERVATIONS`)
that decide a state. Older runs and free text fall back to the keyword map of
``core/kinds.py`` (a small set such as "crack", "joint"): each keyword kind falls back to the
vocabulary kind whose row names it, refined here by a few words of the text ("ice",
"offset")."""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import get_args

from culvert_vision.core.defects import KIND_NAMES, base_kind_of_keyword
from culvert_vision.core.kinds import Observation

#: The closed vocabulary (``core.defects``, where a kind is added).
KINDS: tuple[str, ...] = KIND_NAMES

#: What a v2 answer (and a scene's truth) may observe about a defect.
OBSERVATIONS: tuple[str, ...] = get_args(Observation)

#: Words that refine a keyword kind: (keyword kind, pattern) -> vocabulary kind.
_REFINE: tuple[tuple[str, str, str], ...] = (
    ("joint", r"offset|misalign|step|displac", "joint_offset"),
    ("debris", r"\bice\b|frozen", "ice_invert"),
    ("spall", r"exposed (rebar|reinforc)|rebar (is )?visible", "exposed_rebar"),
    ("crack", r"mortar", "mortar_breakdown"),
)

#: Observations read from free text where no v2 answer gives them (conservative phrases).
_TEXT_OBSERVATIONS: tuple[tuple[str, str], ...] = (
    ("rebar_visible", r"exposed (rebar|reinforc)|rebar (is )?visible"),
    ("active_water", r"active (water|flow|leak)|dripping|running water|flowing"),
    ("perforation", r"perforat|\bholed?\b|through[- ]hole"),
    ("section_loss", r"section loss"),
    ("soil_visible", r"soil (is )?visible|infiltrat\w* (of )?soil"),
    ("heavy_build_up", r"heavy (build[- ]?up|deposit|encrust)"),
)


def normalise_kind(text: str | None) -> str | None:
    """A vocabulary kind from a v2 answer's ``kind`` (tolerant of case, spaces and hyphens);
    None when it names none."""
    if not text:
        return None
    k = re.sub(r"[\s\-/]+", "_", text.strip().lower())
    return k if k in KINDS else None


#: Descriptions the keyword map leaves as "other" that still name a coded defect.
_OTHER: tuple[tuple[str, str], ...] = (("spalling", r"broken (texture|surface|concrete)"),)


def kind_from_text(keyword_kind: str, texts: Iterable[str | None]) -> str | None:
    """The vocabulary kind of a keyword kind (``core/kinds.py``), refined by the texts;
    None for "other" text that names nothing coded."""
    low = " ".join(t for t in texts if t).lower()
    base = base_kind_of_keyword(keyword_kind)
    if base is None:
        return next((k for k, pat in _OTHER if re.search(pat, low)), None)
    for kw, pat, kind in _REFINE:
        if kw == keyword_kind and re.search(pat, low):
            return kind
    return base


def observations_from_text(texts: Iterable[str | None]) -> list[str]:
    """Observations stated in free text (the fallback for runs without v2 answers)."""
    low = " ".join(t for t in texts if t).lower()
    return [obs for obs, pat in _TEXT_OBSERVATIONS if re.search(pat, low)]


def clean_observations(values: Iterable[object]) -> list[str]:
    """The known observations among ``values``, in vocabulary order, without repeats."""
    got = {re.sub(r"[\s\-]+", "_", str(v).strip().lower()) for v in values}
    return [o for o in OBSERVATIONS if o in got]
