"""The findings record of a mission: pydantic models of ``findings.json``, its JSON schema,
loading with errors a user can act on, and a CSV export for spreadsheets.

The record is written by the mission (one entry per region of interest, ROI) and read by the
report, the evaluation and the review sheets. Its contract is ``culvert-vision/findings/1``;
unknown keys are kept (a newer writer may add fields) but every known key is type-checked.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from culvert_vision.report.kinds import kind_of

SCHEMA_ID = "culvert-vision/findings/1"
LABELS: tuple[str, ...] = ("Confirmed", "Partially Confirmed", "Not Confirmed")
Label = Literal["Confirmed", "Partially Confirmed", "Not Confirmed"]


class FindingsError(ValueError):
    """A findings.json is missing, unreadable or does not follow the contract; the message
    names the file, the key and what is expected."""


class _Open(BaseModel):
    # Forward compatible: extra keys survive a load/dump round trip.
    model_config = ConfigDict(extra="allow")


class Extent(_Open):
    """The ROI's patch on the wall in unrolled coordinates (x along, wall angle from the crown,
    clockwise looking along +x). ``angle_end_rad`` >= ``angle_start_rad``; it exceeds 2 pi when
    the patch wraps past the crown."""

    x_min_m: float
    x_max_m: float
    angle_start_rad: float
    angle_end_rad: float

    @field_validator("x_max_m")
    @classmethod
    def _x_order(cls, v: float, info: Any) -> float:
        lo = info.data.get("x_min_m")
        if lo is not None and v < lo:
            raise ValueError(f"x_max_m ({v}) is below x_min_m ({lo})")
        return v

    @field_validator("angle_end_rad")
    @classmethod
    def _a_order(cls, v: float, info: Any) -> float:
        lo = info.data.get("angle_start_rad")
        if lo is not None and v < lo:
            raise ValueError(
                f"angle_end_rad ({v}) is below angle_start_rad ({lo}); a patch across the "
                "crown keeps its start in [0, 2 pi) and lets the end exceed 2 pi"
            )
        return v


class Closeup(_Open):
    """One camera-2 close-up of the ROI."""

    path: str
    sha256: str | None = None
    pan_deg: float | None = None
    tilt_deg: float | None = None
    x_m: float | None = None


class Viewpoint(_Open):
    """The planner's viewpoint for the ROI (camera-2 pose) and its cost terms."""

    feasible: bool = True
    reason: str | None = None
    pan_deg: float | None = None
    tilt_deg: float | None = None
    x_m: float | None = None
    cost: float | None = None
    terms: dict[str, float | None] = Field(default_factory=dict)


class Call(_Open):
    """Which backend, model and prompt (version) produced an answer; times where known."""

    backend: str | None = None
    model: str | None = None
    prompt: str | None = None
    latency_s: float | None = None


class Provenance(_Open):
    proposal: Call | None = None
    assessment: Call | None = None


class Finding(_Open):
    """One region of interest: proposal, location on the wall, close-ups, assessment."""

    id: str = Field(min_length=1)
    # None when the ROI could not be placed on the wall (no depth, no culvert fit).
    x_m: float | None = Field(description="distance from the portal along the axis, m")
    clock: float | None = Field(description="clock position in hours, (0, 12], 12 at the crown")
    clock_label: str | None = None
    label: Label | None = None
    description: str | None = None
    waypoint: int | None = None
    frame: str | None = None
    box: tuple[float, float, float, float]
    rationale: str = ""
    confidence: float | None = None
    follow_up_probability: float | None = None
    center_S: tuple[float, float, float] | None = None
    extent: Extent | None = None
    size_m: tuple[float, float] | None = None
    closeups: list[Closeup] = Field(default_factory=list)
    viewpoint: Viewpoint | None = None
    provenance: Provenance | None = None
    merged_from: list[str] = Field(default_factory=list)
    warnings: list[str] = Field(default_factory=list)

    @field_validator("box")
    @classmethod
    def _box(cls, v: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        x0, y0, x1, y1 = v
        if not all(math.isfinite(c) and -1e-6 <= c <= 1 + 1e-6 for c in v):
            raise ValueError(f"box {list(v)} must be [x0, y0, x1, y1] normalised to [0, 1]")
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"box {list(v)} is empty: need x1 > x0 and y1 > y0")
        return v

    @field_validator("clock")
    @classmethod
    def _clock(cls, v: float | None) -> float | None:
        if v is None:
            return v
        if not (math.isfinite(v) and 0.0 <= v <= 12.0 + 1e-9):
            raise ValueError(f"clock {v} must be hours in (0, 12] (12 at the crown)")
        return v

    @property
    def kind(self) -> str:
        """Defect kind from the assessment description, else the rationale (see kinds.py)."""
        texts: list[str | None] = []
        if self.label != "Not Confirmed":
            texts.append(self.description)
        texts.append(self.rationale)
        return kind_of(texts)

    @property
    def placed(self) -> bool:
        """Whether the finding has a position on the wall."""
        return self.x_m is not None and self.clock is not None

    @property
    def sort_key(self) -> tuple[float, str]:
        """Order along the culvert; unplaced findings last."""
        return (self.x_m if self.x_m is not None else math.inf, self.id)

    @property
    def clock_text(self) -> str:
        if self.clock is None:
            return "clock unknown"
        return self.clock_label or f"{self.clock:.1f} h"

    @property
    def anchor(self) -> str:
        """An HTML id safe for this finding."""
        return "finding-" + "".join(c if c.isalnum() or c in "-_" else "_" for c in self.id)


class Summary(_Open):
    status: Literal["completed", "interrupted"] | str = "completed"
    waypoints: int | list[Any] | None = None
    length_covered_m: float | None = None
    sim_time_s: float | None = None
    wall_time_s: float | None = None

    @property
    def n_waypoints(self) -> int | None:
        if isinstance(self.waypoints, list):
            return len(self.waypoints)
        return self.waypoints


class FindingsFile(_Open):
    """The whole ``findings.json``."""

    schema_: Literal["culvert-vision/findings/1"] = Field(
        "culvert-vision/findings/1", alias="schema"
    )
    mission_id: str | None = None
    scene: str | None = None
    findings: list[Finding] = Field(default_factory=list)
    summary: Summary = Field(default_factory=Summary)

    model_config = ConfigDict(extra="allow", populate_by_name=True)

    def to_json(self) -> dict[str, Any]:
        return self.model_dump(mode="json", by_alias=True)


def findings_schema() -> dict[str, Any]:
    """JSON schema (draft 2020-12) of findings.json, generated from the models."""
    s = FindingsFile.model_json_schema(by_alias=True)
    s["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    s["$id"] = SCHEMA_ID
    s["title"] = "culvert-vision findings"
    return s


def shipped_schema_path() -> Path:
    """The schema file that ships with the package (kept equal to :func:`findings_schema`)."""
    return Path(__file__).with_name("findings.schema.json")


def _format_errors(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        lines.append(f"{source}: {key}: {e['msg']}")
    return "\n".join(lines)


def parse_findings(data: Any, source: str = "findings.json") -> FindingsFile:
    """Validate a decoded findings document; raises :class:`FindingsError` naming each bad key."""
    if not isinstance(data, dict):
        raise FindingsError(f"{source}: expected a JSON object, found {type(data).__name__}")
    schema = data.get("schema")
    if schema is not None and schema != SCHEMA_ID:
        raise FindingsError(
            f"{source}: schema '{schema}' is not supported; this version reads '{SCHEMA_ID}'"
        )
    try:
        ff = FindingsFile.model_validate(data)
    except ValidationError as err:
        raise FindingsError(_format_errors(err, source)) from None
    ids = [f.id for f in ff.findings]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise FindingsError(f"{source}: finding ids must be unique; repeated: {', '.join(dup)}")
    return ff


def load_findings(path: str | Path) -> FindingsFile:
    """Load and validate ``findings.json`` (a file, or a run folder holding one)."""
    p = Path(path)
    if p.is_dir():
        p = p / "findings.json"
    if not p.is_file():
        raise FindingsError(
            f"{p}: no findings.json here; is this a run folder (runs/<mission-id>/) of a mission "
            "that reached its report step?"
        )
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FindingsError(f"{p}: not readable as JSON ({exc})") from None
    return parse_findings(data, str(p))


CSV_COLUMNS: tuple[str, ...] = (
    "id",
    "waypoint",
    "x_m",
    "clock",
    "clock_label",
    "kind",
    "label",
    "description",
    "rationale",
    "confidence",
    "follow_up_probability",
    "size_along_m",
    "size_around_m",
    "x_min_m",
    "x_max_m",
    "angle_start_deg",
    "angle_end_deg",
    "box_x0",
    "box_y0",
    "box_x1",
    "box_y1",
    "frame",
    "closeups",
    "viewpoint_feasible",
    "viewpoint_reason",
    "pan_deg",
    "tilt_deg",
    "proposal_backend",
    "proposal_model",
    "proposal_prompt",
    "assessment_backend",
    "assessment_model",
    "assessment_prompt",
    "merged_from",
    "warnings",
)


def _num(v: float | None, nd: int = 4) -> str:
    return "" if v is None or not math.isfinite(v) else f"{round(v, nd):g}"


def finding_row(f: Finding) -> dict[str, str]:
    """One finding as a flat CSV row (strings; degrees at this edge)."""
    e, vp, pv = f.extent, f.viewpoint, f.provenance
    prop = pv.proposal if pv else None
    ass = pv.assessment if pv else None
    return {
        "id": f.id,
        "waypoint": "" if f.waypoint is None else str(f.waypoint),
        "x_m": _num(f.x_m, 3),
        "clock": _num(f.clock, 2),
        "clock_label": f.clock_label or "",
        "kind": f.kind,
        "label": f.label or "",
        "description": f.description or "",
        "rationale": f.rationale,
        "confidence": _num(f.confidence, 3),
        "follow_up_probability": _num(f.follow_up_probability, 3),
        "size_along_m": _num(f.size_m[0], 3) if f.size_m else "",
        "size_around_m": _num(f.size_m[1], 3) if f.size_m else "",
        "x_min_m": _num(e.x_min_m, 3) if e else "",
        "x_max_m": _num(e.x_max_m, 3) if e else "",
        "angle_start_deg": _num(math.degrees(e.angle_start_rad), 1) if e else "",
        "angle_end_deg": _num(math.degrees(e.angle_end_rad), 1) if e else "",
        "box_x0": _num(f.box[0]),
        "box_y0": _num(f.box[1]),
        "box_x1": _num(f.box[2]),
        "box_y1": _num(f.box[3]),
        "frame": f.frame or "",
        "closeups": ";".join(c.path for c in f.closeups),
        "viewpoint_feasible": "" if vp is None else str(vp.feasible).lower(),
        "viewpoint_reason": (vp.reason or "") if vp else "",
        "pan_deg": _num(vp.pan_deg, 2) if vp else "",
        "tilt_deg": _num(vp.tilt_deg, 2) if vp else "",
        "proposal_backend": (prop.backend or "") if prop else "",
        "proposal_model": (prop.model or "") if prop else "",
        "proposal_prompt": (prop.prompt or "") if prop else "",
        "assessment_backend": (ass.backend or "") if ass else "",
        "assessment_model": (ass.model or "") if ass else "",
        "assessment_prompt": (ass.prompt or "") if ass else "",
        "merged_from": ";".join(f.merged_from),
        "warnings": "; ".join(f.warnings),
    }


def _csv_safe(s: str) -> str:
    # A cell starting with = + - @ is a formula to a spreadsheet; VLM text is data, never code.
    return "'" + s if s[:1] in ("=", "+", "-", "@", "\t", "\r") and not _is_number(s) else s


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def write_findings_csv(
    findings: Sequence[Finding],
    path: str | Path,
    extra: Callable[[Finding], dict[str, str]] | None = None,
    extra_columns: Sequence[str] = (),
) -> Path:
    """Write findings as CSV (UTF-8 with BOM so spreadsheets detect the encoding), one row
    per finding; ``extra`` adds ``extra_columns`` to each row (the condition coding's PACP
    observation columns)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8-sig") as fh:
        w = csv.DictWriter(fh, fieldnames=[*CSV_COLUMNS, *extra_columns])
        w.writeheader()
        for f in findings:
            row = finding_row(f) | (extra(f) if extra else {})
            w.writerow({k: _csv_safe(v) for k, v in row.items()})
    tmp.replace(p)
    return p
