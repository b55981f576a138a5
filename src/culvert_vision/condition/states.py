"""Condition states, PACP codes and grades, element quantities and the suggested ratings: pure
functions of measurements, observations and a :class:`ConditionConfig`.

A state comes with the rule that produced it (text an inspector can check). A quantity known
only as an upper bound (a crack below the close-up's resolution) gives a *range* of states; the
reported state is the range's upper end (conservative), and the finding is flagged for a closer
view. Ratings are suggestions: the rule that fired is returned with them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from culvert_vision.condition.config import ConditionConfig, RatingRule, StateRule

M_PER_FT = 0.3048


@dataclass(frozen=True)
class StateResult:
    """A condition state (1-4), the range it may lie in, and why."""

    cs: int
    cs_range: tuple[int, int]
    rule: str


def _state_of_value(limits: tuple[float, float, float], v: float) -> int:
    for cs, upper in enumerate(limits, start=1):
        if v <= upper:
            return cs
    return 4


def condition_state(
    rule: StateRule,
    values: Mapping[str, float | None],
    bounds: Mapping[str, float | None] | None = None,
    observations: Sequence[str] = (),
) -> StateResult:
    """The state of one defect under ``rule``: each measured quantity in ``rule.by`` (``values``,
    or an upper bound in ``bounds`` when only that is known) gives a state; the worst counts;
    observations in ``rule.raise_to`` raise it; ``rule.default`` when nothing decides."""
    bounds = bounds or {}
    lo = hi = 0
    why: list[str] = []
    for q in rule.by:
        lim = rule.limits[q]
        v = values.get(q)
        b = bounds.get(q)
        if v is not None and math.isfinite(v):
            s = _state_of_value(lim, v)
            lo, hi = max(lo, s), max(hi, s)
            why.append(f"{q.replace('_mm', '')} {v:.3g} mm -> CS{s} (limits {_fmt_limits(lim)})")
        elif b is not None and math.isfinite(b):
            s_lo, s_hi = _state_of_value(lim, 0.0), _state_of_value(lim, b)
            lo, hi = max(lo, s_lo), max(hi, s_hi)
            rng = f"CS{s_lo}" if s_lo == s_hi else f"CS{s_lo}-{s_hi}"
            why.append(f"{q.replace('_mm', '')} < {b:.2g} mm (below resolution) -> {rng}")
    if hi == 0:
        lo = hi = rule.default
        why.append(f"no measurement decides: default CS{rule.default}")
    for obs in observations:
        cs = rule.raise_to.get(obs)
        if cs is not None and cs > hi:
            why.append(f"{obs.replace('_', ' ')} -> CS{cs}")
            hi = cs
            lo = max(lo, cs)
    return StateResult(hi, (lo, hi), "; ".join(why))


def _fmt_limits(lim: tuple[float, float, float]) -> str:
    return "/".join("inf" if math.isinf(v) else f"{v:g}" for v in lim)


# -- PACP ------------------------------------------------------------------------------------


def crack_pacp(
    orientation: str | None, width_mm: float | None, fracture_above_mm: float | None
) -> str:
    """PACP crack (C) or fracture (F) code with its orientation: L longitudinal,
    C circumferential, M multiple (a pattern of several directions), S spiral (diagonal)."""
    base = (
        "F"
        if (width_mm is not None and fracture_above_mm is not None and width_mm > fracture_above_mm)
        else "C"
    )
    suffix = {"longitudinal": "L", "circumferential": "C", "diagonal": "S", "multiple": "M"}.get(
        orientation or "", "M"
    )
    return base + suffix


def is_structural(code: str, cfg: ConditionConfig) -> bool:
    if code in cfg.pacp_om_codes:
        return False
    return any(code.startswith(p) for p in cfg.pacp_structural_prefixes)


def _count_char(n: int) -> str:
    """PACP quick-rating counts: 1-9, then A-Z for 10-35 (more is capped at Z)."""
    if n < 10:
        return str(n)
    return chr(ord("A") + min(n - 10, 25))


def quick_rating(grades: Sequence[int]) -> str:
    """PACP quick rating: the highest grade and how often it occurs, then the next highest
    grade and its count (``0000`` with no graded observations), e.g. ``5142``."""
    gs = sorted((int(g) for g in grades if 1 <= int(g) <= 5), reverse=True)
    if not gs:
        return "0000"
    g1 = gs[0]
    n1 = gs.count(g1)
    rest = [g for g in gs if g < g1]
    if not rest:
        return f"{g1}{_count_char(n1)}00"
    g2 = rest[0]
    return f"{g1}{_count_char(n1)}{g2}{_count_char(rest.count(g2))}"


# -- element quantities ---------------------------------------------------------------------


@dataclass(frozen=True)
class ElementQuantity:
    """Barrel length (m) of one AASHTO element in each condition state."""

    element: int
    name: str
    material: str
    total_m: float
    cs_m: tuple[float, float, float, float]
    defects: tuple[int, ...] = ()

    @property
    def cs_ft(self) -> tuple[float, float, float, float]:
        return tuple(v / M_PER_FT for v in self.cs_m)  # type: ignore[return-value]

    @property
    def total_ft(self) -> float:
        return self.total_m / M_PER_FT


@dataclass(frozen=True)
class StatedInterval:
    """An axial stretch of barrel [x0, x1] (m) in a condition state, on a material."""

    x0_m: float
    x1_m: float
    cs: int
    defect: int | None = None


def element_quantities(
    sections: Sequence[tuple[float, float, str]],
    intervals: Sequence[StatedInterval],
    cfg: ConditionConfig,
    step_m: float = 0.01,
    inspected_m: tuple[float, float] | None = None,
) -> list[ElementQuantity]:
    """Barrel length per element and condition state. ``sections`` are (x0, x1, material);
    every metre of barrel takes the worst state of the defects covering it, CS1 elsewhere.
    ``inspected_m`` limits the totals to the stretch the mission covered."""
    out: list[ElementQuantity] = []
    for x0, x1, material in sections:
        spec = cfg.elements.get(material)
        if spec is None:
            continue
        a, b = x0, x1
        if inspected_m is not None:
            a, b = max(a, inspected_m[0]), min(b, inspected_m[1])
        if b <= a:
            continue
        n = max(1, round((b - a) / step_m))
        xs = a + (np.arange(n) + 0.5) * (b - a) / n
        state = np.ones(n, dtype=np.int8)
        defects: set[int] = set()
        for iv in intervals:
            m = (xs >= iv.x0_m) & (xs <= iv.x1_m)
            if not m.any() and a <= 0.5 * (iv.x0_m + iv.x1_m) < b:
                # Narrower than a step (a crack across the barrel): its nearest step.
                m = np.zeros(n, bool)
                m[int(np.clip((0.5 * (iv.x0_m + iv.x1_m) - a) / (b - a) * n, 0, n - 1))] = True
            if m.any():
                state[m] = np.maximum(state[m], iv.cs)
                if iv.defect is not None:
                    defects.add(iv.defect)
        dx = (b - a) / n
        cs_m = tuple(float(np.count_nonzero(state == k) * dx) for k in (1, 2, 3, 4))
        out.append(
            ElementQuantity(spec.element, spec.name, material, b - a, cs_m, tuple(sorted(defects)))  # type: ignore[arg-type]
        )
    return _merge_elements(out)


def _merge_elements(qs: list[ElementQuantity]) -> list[ElementQuantity]:
    """One row per element (a material may occur in several sections)."""
    by: dict[int, ElementQuantity] = {}
    for q in qs:
        p = by.get(q.element)
        if p is None:
            by[q.element] = q
            continue
        by[q.element] = ElementQuantity(
            q.element,
            q.name,
            q.material,
            p.total_m + q.total_m,
            tuple(a + b for a, b in zip(p.cs_m, q.cs_m, strict=True)),  # type: ignore[arg-type]
            tuple(sorted(set(p.defects) | set(q.defects))),
        )
    return [by[k] for k in sorted(by)]


# -- ratings ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SuggestedRating:
    """A rating suggested for the inspector, with the rule that produced it and the facts."""

    scale: str
    rating: int
    rule: str
    facts: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "scale": self.scale,
            "rating": self.rating,
            "rule": self.rule,
            "facts": self.facts,
            "suggestion": True,
        }


def rating_facts(quantities: Sequence[ElementQuantity]) -> dict[str, Any]:
    """Worst state present and the share of barrel length in each state."""
    total = sum(q.total_m for q in quantities)
    cs = [sum(q.cs_m[k] for q in quantities) for k in range(4)]
    worst = max((k + 1 for k in range(4) if cs[k] > 1e-9), default=1)
    share = [v / total if total > 0 else 0.0 for v in cs]
    return {
        "worst": worst,
        "total_m": total,
        "cs_m": cs,
        "cs2_share": share[1],
        "cs3_share": share[2],
        "cs4_share": share[3],
    }


def _fires(rule: RatingRule, facts: Mapping[str, Any]) -> bool:
    c = rule.if_
    if c.worst is not None and facts["worst"] != c.worst:
        return False
    for k in ("cs2_share", "cs3_share", "cs4_share"):
        lim = getattr(c, f"{k}_above")
        if lim is not None and not facts[k] > lim:
            return False
    return True


def suggest_rating(
    scale: str, rules: Sequence[RatingRule], facts: Mapping[str, Any]
) -> SuggestedRating:
    """The first rule that holds for ``facts`` (the last rule always holds)."""
    for r in rules:
        if _fires(r, facts):
            return SuggestedRating(scale, r.rating, r.why, dict(facts))
    raise ValueError(f"{scale}: no rating rule holds; the last rule must be a fallback")


__all__ = [
    "M_PER_FT",
    "ElementQuantity",
    "StateResult",
    "StatedInterval",
    "SuggestedRating",
    "condition_state",
    "crack_pacp",
    "element_quantities",
    "is_structural",
    "quick_rating",
    "rating_facts",
    "suggest_rating",
]
