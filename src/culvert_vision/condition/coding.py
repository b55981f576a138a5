"""Coding one finding the way a culvert owner's tools read it: element and defect (AASHTO), PACP
code and grade, condition state with its rule; and the whole culvert: element quantities per
state, PACP quick ratings, suggested NBI and NYSDOT ratings. Pure functions of the kind, the
material, the measurement and the observations."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from culvert_vision.condition.config import ConditionConfig
from culvert_vision.condition.measure import Measurement
from culvert_vision.condition.states import (
    M_PER_FT,
    ElementQuantity,
    StatedInterval,
    SuggestedRating,
    condition_state,
    crack_pacp,
    element_quantities,
    is_structural,
    quick_rating,
    rating_facts,
    suggest_rating,
)
from culvert_vision.core.defects import KIND_NAMES


@dataclass(frozen=True)
class CodedFinding:
    """A finding in the owner's terms. ``cs`` is None for O&M observations (debris, ice) and
    for findings not confirmed; ``counted`` says whether it enters the element quantities."""

    finding_id: str
    label: str | None
    kind: str | None
    kind_source: str  # "v2" (the VLM named it), "text" (keyword fallback), "truth", "none"
    material: str | None
    element: int | None = None
    element_name: str | None = None
    defect: int | None = None
    defect_name: str | None = None
    pacp: str | None = None
    grade: int | None = None
    structural: bool | None = None
    cs: int | None = None
    cs_range: tuple[int, int] | None = None
    cs_rule: str = ""
    observations: tuple[str, ...] = ()
    measurement: Measurement | None = None
    x_m: float | None = None
    x_start_m: float | None = None
    x_end_m: float | None = None
    clock_from: float | None = None
    clock_to: float | None = None
    counted: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def continuous(self) -> bool:
        """PACP continuous defect: one that runs more than 1 m (3.3 ft) along the barrel."""
        if self.x_start_m is None or self.x_end_m is None:
            return False
        return self.x_end_m - self.x_start_m > 1.0

    @property
    def state_text(self) -> str:
        if self.cs is None:
            return ""
        lo, hi = self.cs_range or (self.cs, self.cs)
        return f"CS{self.cs}" if lo == hi else f"CS{lo}-{hi}"

    def to_json(self) -> dict[str, Any]:
        return {
            "finding": self.finding_id,
            "label": self.label,
            "kind": self.kind,
            "kind_source": self.kind_source,
            "material": self.material,
            "element": self.element,
            "element_name": self.element_name,
            "defect": self.defect,
            "defect_name": self.defect_name,
            "pacp": self.pacp,
            "grade": self.grade,
            "structural": self.structural,
            "cs": self.cs,
            "cs_range": list(self.cs_range) if self.cs_range else None,
            "cs_rule": self.cs_rule,
            "observations": list(self.observations),
            "measurement": None if self.measurement is None else self.measurement.to_json(),
            "x_m": self.x_m,
            "x_start_m": self.x_start_m,
            "x_end_m": self.x_end_m,
            "clock_from": self.clock_from,
            "clock_to": self.clock_to,
            "continuous": self.continuous,
            "counted": self.counted,
            "notes": list(self.notes),
        }


def measured_values(
    m: Measurement | None,
) -> tuple[dict[str, float | None], dict[str, float | None]]:
    """Quantities a state rule reads (width_mm, depth_mm, across_mm) and upper bounds."""
    if m is None or not m.found:
        return {}, {}
    values: dict[str, float | None] = {"width_mm": m.width_mm, "across_mm": m.across_mm}
    bounds: dict[str, float | None] = {"width_mm": m.width_below_mm}
    if m.truncated:
        values.pop("across_mm")  # a lower bound decides nothing upwards-safe; leave to default
    return values, bounds


def code_finding(
    cfg: ConditionConfig,
    *,
    finding_id: str,
    label: str | None,
    kind: str | None,
    kind_source: str,
    material: str | None,
    measurement: Measurement | None,
    observations: Sequence[str] = (),
    x_m: float | None = None,
    x_range_m: tuple[float, float] | None = None,
    clock_range: tuple[float, float] | None = None,
    extra_values: dict[str, float | None] | None = None,
) -> CodedFinding:
    """Element, defect, PACP code and grade and condition state of one finding. Findings not
    confirmed get no code; kinds outside the vocabulary get no code either (a note says so)."""
    base: dict[str, Any] = {
        "finding_id": finding_id,
        "label": label,
        "kind": kind,
        "kind_source": kind_source,
        "material": material,
        "observations": tuple(observations),
        "measurement": measurement,
        "x_m": x_m,
    }
    m = measurement
    if m is not None and m.found and m.x_min_m is not None and m.x_max_m is not None:
        x_range_m = (m.x_min_m, m.x_max_m)
        if m.angle_start_rad is not None and m.angle_end_rad is not None:
            clock_range = (_clock(m.angle_start_rad), _clock(m.angle_end_rad))
    if x_range_m is not None:
        base["x_start_m"], base["x_end_m"] = x_range_m
    if clock_range is not None:
        base["clock_from"], base["clock_to"] = clock_range
    if label not in ("Confirmed", "Partially Confirmed"):
        why = "not confirmed" if label == "Not Confirmed" else "not assessed"
        return CodedFinding(**base, notes=(f"{why}: not coded",))
    spec = cfg.kinds.get(kind or "")
    code = cfg.code_for(kind or "", material)
    if spec is None or code is None:
        why = (
            f"has no code in condition config {cfg.name}"
            if kind in KIND_NAMES
            else "is outside the vocabulary"
        )
        return CodedFinding(**base, notes=(f"kind {kind or 'unknown'} {why}: not coded",))
    el = cfg.elements.get(material or "")
    pacp, grade = code.pacp, code.grade
    values, bounds = measured_values(m)
    if extra_values:
        values.update({k: v for k, v in extra_values.items() if v is not None})
    if pacp == "C":
        pacp = crack_pacp(
            m.orientation if m else None, values.get("width_mm"), spec.fracture_above_mm
        )
    if spec.pacp_by_width and (values.get("width_mm") or 0) > spec.pacp_by_width.limit_mm:
        pacp = spec.pacp_by_width.above
    if spec.pacp_by_depth and (values.get("depth_mm") or 0) > spec.pacp_by_depth.limit_mm:
        pacp = spec.pacp_by_depth.above
    for obs in observations:
        pacp = spec.pacp_raise.get(obs, pacp)
        grade = max(grade, spec.grade_raise.get(obs, grade))
    if pacp.startswith("F"):
        grade = max(grade, 3)
    cs = cs_range = None
    rule = ""
    counted = False
    if spec.state is not None and code.defect is not None:
        st = condition_state(spec.state, values, bounds, observations)
        cs, cs_range, rule = st.cs, st.cs_range, st.rule
        counted = el is not None
    notes = list(m.notes) if m else []
    return CodedFinding(
        **base,
        element=el.element if el else None,
        element_name=el.name if el else None,
        defect=code.defect,
        defect_name=code.name,
        pacp=pacp,
        grade=grade,
        structural=is_structural(pacp, cfg),
        cs=cs,
        cs_range=cs_range,
        cs_rule=rule,
        counted=counted,
        notes=tuple(notes),
    )


def _clock(angle_rad: float) -> float:
    h = (angle_rad % (2 * math.pi)) / (2 * math.pi) * 12.0
    return 12.0 if h <= 1e-9 else h


@dataclass(frozen=True)
class CulvertSummary:
    """The culvert's condition from its coded findings (suggestions for the inspector)."""

    elements: list[ElementQuantity]
    quick_rating: str
    quick_rating_structural: str
    quick_rating_om: str
    nbi: SuggestedRating
    nysdot: SuggestedRating
    inspected_m: tuple[float, float] | None

    def to_json(self) -> dict[str, Any]:
        return {
            "elements": [
                {
                    "element": q.element,
                    "name": q.name,
                    "material": q.material,
                    "total_m": q.total_m,
                    "total_ft": q.total_ft,
                    "cs_m": list(q.cs_m),
                    "cs_ft": list(q.cs_ft),
                    "defects": list(q.defects),
                }
                for q in self.elements
            ],
            "quick_rating": self.quick_rating,
            "quick_rating_structural": self.quick_rating_structural,
            "quick_rating_om": self.quick_rating_om,
            "nbi": self.nbi.to_json(),
            "nysdot": self.nysdot.to_json(),
            "inspected_m": list(self.inspected_m) if self.inspected_m else None,
            "m_per_ft": M_PER_FT,
        }


def summarise(
    cfg: ConditionConfig,
    coded: Sequence[CodedFinding],
    sections: Sequence[tuple[float, float, str]],
    inspected_m: tuple[float, float] | None = None,
) -> CulvertSummary:
    """Element quantities, quick ratings and suggested ratings over the coded findings."""
    intervals = [
        StatedInterval(c.x_start_m, c.x_end_m, c.cs, c.defect)
        for c in coded
        if c.counted and c.cs is not None and c.x_start_m is not None and c.x_end_m is not None
    ]
    qs = element_quantities(sections, intervals, cfg, inspected_m=inspected_m)
    graded = [c for c in coded if c.grade is not None and c.pacp is not None]
    facts = rating_facts(qs)
    return CulvertSummary(
        elements=qs,
        quick_rating=quick_rating([c.grade for c in graded if c.grade]),
        quick_rating_structural=quick_rating([c.grade for c in graded if c.grade and c.structural]),
        quick_rating_om=quick_rating([c.grade for c in graded if c.grade and not c.structural]),
        nbi=suggest_rating("NBI 0-9 (SNBI B.C.04)", cfg.nbi_rules, facts),
        nysdot=suggest_rating("NYSDOT 1-7", cfg.nysdot_rules, facts),
        inspected_m=inspected_m,
    )


def truth_state(
    cfg: ConditionConfig,
    *,
    kind: str,
    material: str | None,
    width_mm: float | None,
    depth_mm: float | None,
    across_mm: float | None,
    observations: Sequence[str] = (),
) -> tuple[int | None, str]:
    """The condition state the thresholds give a defect of known dimensions (the simulator's
    truth where a scene does not state it); None for O&M kinds and kinds outside the config."""
    spec = cfg.kinds.get(kind)
    code = cfg.code_for(kind, material)
    if spec is None or spec.state is None or code is None or code.defect is None:
        return None, "not an element defect"
    st = condition_state(
        spec.state,
        {"width_mm": width_mm, "depth_mm": depth_mm, "across_mm": across_mm},
        {},
        observations,
    )
    return st.cs, st.rule
