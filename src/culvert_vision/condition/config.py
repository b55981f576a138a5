"""The condition-coding configuration (``configs/condition/*.yaml``): the closed defect
vocabulary with its AASHTO element/defect and PACP codes, the condition-state thresholds, the
resolution limits of measurement and the rules of the suggested ratings. Validated strictly, so
an agency's own file with a typo fails with the key named instead of falling back silently."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from culvert_vision.config.loader import ConfigError, load_model, packaged_config_path
from culvert_vision.core.defects import KIND_NAMES

DEFAULT_CONDITION_CONFIG = "aashto-mbei-2019"
Quantity = Literal["width_mm", "depth_mm", "across_mm"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ElementSpec(_Strict):
    element: int
    name: str


class MeasurementSpec(_Strict):
    crack_min_width_px: float = Field(default=1.5, gt=0)
    crack_contrast: float = Field(default=0.9, gt=0, le=1)
    min_crack_length_mm: float = Field(default=30.0, ge=0)
    width_rel_uncertainty: float = Field(default=0.15, ge=0)
    size_rel_uncertainty: float = Field(default=0.10, ge=0)


class DefectCode(_Strict):
    defect: int | None  # AASHTO defect number; None: an O&M observation, no element state
    name: str
    pacp: str = Field(min_length=1)
    grade: int = Field(ge=1, le=5)


class StateRule(_Strict):
    """How a kind's condition state is decided: the measured quantities in ``by`` against
    ``limits`` (upper bounds of CS1, CS2 and CS3: above the last is CS4), raised by
    observations (``raise_to``), ``default`` when nothing is measured or observed."""

    default: int = Field(ge=1, le=4)
    by: list[Quantity] = []
    limits: dict[Quantity, tuple[float, float, float]] = {}
    raise_to: dict[str, int] = {}

    @model_validator(mode="after")
    def _check(self) -> StateRule:
        for q in self.by:
            if q not in self.limits:
                raise ValueError(f"state rule decides by {q!r} but gives no limits for it")
        for q, lim in self.limits.items():
            if not (lim[0] <= lim[1] <= lim[2]) or any(math.isnan(v) for v in lim):
                raise ValueError(f"limits of {q} must be increasing upper bounds, got {list(lim)}")
        for obs, cs in self.raise_to.items():
            if not 1 <= cs <= 4:
                raise ValueError(f"raise_to {obs}: condition state must be 1-4, got {cs}")
        return self


class ThresholdCode(_Strict):
    limit_mm: float
    above: str


class KindSpec(_Strict):
    """One kind's coding, keyed in :attr:`ConditionConfig.kinds` by its vocabulary name."""

    phrase: str
    defects: dict[str, DefectCode] = Field(min_length=1)  # material or "any" -> codes
    state: StateRule | None  # None: O&M only, not counted in element states
    pacp_raise: dict[str, str] = {}  # observation -> PACP code that replaces the base one
    grade_raise: dict[str, int] = {}  # observation -> PACP grade at least this
    fracture_above_mm: float | None = None  # cracks: wider ones are coded as fractures
    pacp_by_width: ThresholdCode | None = None
    pacp_by_depth: ThresholdCode | None = None


class RuleIf(_Strict):
    worst: int | None = Field(default=None, ge=1, le=4)
    cs2_share_above: float | None = None
    cs3_share_above: float | None = None
    cs4_share_above: float | None = None


class RatingRule(_Strict):
    if_: RuleIf = Field(alias="if")
    rating: int = Field(ge=0, le=9)
    why: str

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class ConditionConfig(_Strict):
    name: str
    sources: dict[str, str] = Field(min_length=1)
    verify_note: str
    elements: dict[str, ElementSpec]
    measurement: MeasurementSpec = MeasurementSpec()
    kinds: dict[str, KindSpec] = Field(min_length=1)
    pacp_structural_prefixes: list[str]
    pacp_om_codes: list[str]
    nbi_rules: list[RatingRule] = Field(min_length=1)
    nysdot_rules: list[RatingRule] = Field(min_length=1)

    @model_validator(mode="after")
    def _check(self) -> ConditionConfig:
        unknown = [k for k in self.kinds if k not in KIND_NAMES]
        if unknown:
            raise ValueError(
                f"kinds {', '.join(map(repr, unknown))} are not in the defect vocabulary "
                f"({', '.join(KIND_NAMES)}); a new kind is added to "
                "culvert_vision/core/defects.py first"
            )
        for rules, name in ((self.nbi_rules, "nbi_rules"), (self.nysdot_rules, "nysdot_rules")):
            last = rules[-1].if_
            if last != RuleIf():
                raise ValueError(f"{name}: the last rule must have an empty 'if' (a fallback)")
        return self

    def code_for(self, kind: str, material: str | None) -> DefectCode | None:
        """The AASHTO/PACP codes of ``kind`` on ``material`` (else the kind's ``any``)."""
        spec = self.kinds.get(kind)
        if spec is None:
            return None
        if material is not None and material in spec.defects:
            return spec.defects[material]
        if "any" in spec.defects:
            return spec.defects["any"]
        return next(iter(spec.defects.values()))


def condition_config_path(name_or_path: str | Path) -> Path:
    s = str(name_or_path)
    if s.endswith((".yaml", ".yml")) or "/" in s:
        return Path(s)
    p = packaged_config_path("condition", f"{s}.yaml")
    if not p.exists():
        shipped = sorted(q.stem for q in Path(packaged_config_path("condition")).glob("*.yaml"))
        raise ConfigError(
            f"no shipped condition config named {s!r}; shipped: {', '.join(shipped)} "
            "(or give the path of your agency's YAML file with the same keys)"
        )
    return p


def load_condition_config(name_or_path: str | Path = DEFAULT_CONDITION_CONFIG) -> ConditionConfig:
    """A shipped condition config by name, or an agency's file by path; raises
    :class:`ConfigError` naming the file and the bad key."""
    return load_model(condition_config_path(name_or_path), ConditionConfig)
