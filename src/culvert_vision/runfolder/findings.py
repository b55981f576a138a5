"""``findings.json``: pydantic models of the findings record, its JSON schema, loading with
errors a user can act on, and writing it validated.

The record is written by the mission (one entry per region of interest, ROI) and read by the
report, the evaluation, the history and the review sheets. Its contract is
``culvert-vision/findings/1`` (shipped as ``findings.schema.json`` beside this module, kept
equal to :func:`findings_schema` by a test); unknown keys are kept (a newer writer may add
fields) but every known key is type-checked. :func:`write_findings` validates before it
writes: an invalid document is kept as ``findings.invalid.json`` and the error names the key.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from culvert_vision.core.kinds import kind_of
from culvert_vision.core.ports import ASSESSMENT_LABELS, AssessmentLabel
from culvert_vision.errors import UserError
from culvert_vision.runfolder.atomic import atomic_write_bytes, json_bytes, set_aside
from culvert_vision.runfolder.layout import FINDINGS_INVALID_JSON, FINDINGS_JSON, FINDINGS_SCHEMA

SCHEMA_ID = FINDINGS_SCHEMA
#: The assessment labels (the core's, one place), in the order a report lists them.
LABELS: tuple[str, ...] = ASSESSMENT_LABELS
#: The labels that confirm a defect (at least in part).
POSITIVE_LABELS: tuple[str, ...] = tuple(lb for lb in LABELS if lb != "Not Confirmed")
Label = AssessmentLabel


class FindingsError(UserError, ValueError):
    """A findings.json is missing, unreadable or does not follow the contract; the message
    names the file, the key and what is expected."""


class FindingsWriteError(ValueError):
    """The program produced a findings document that breaks the contract: a bug, not a user
    error (it keeps its traceback). The document is kept as ``findings.invalid.json``; the
    message names each bad key."""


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


class Tile(_Open):
    """One close-up of a tiled ROI: the wall patch it was planned for, its stop's pose, the
    share of the ROI's patch it covers, and why not when it was not imaged."""

    id: str
    feasible: bool = True
    reason: str | None = None
    pan_deg: float | None = None
    tilt_deg: float | None = None
    x_m: float | None = None
    extent: Extent | None = None
    covered_share: float = 0.0


class Viewpoint(_Open):
    """The planner's viewpoint for the ROI (camera-2 pose) and its cost terms; for an ROI no
    single close-up frames, its tiles and the share of its patch they cover."""

    feasible: bool = True
    reason: str | None = None
    pan_deg: float | None = None
    tilt_deg: float | None = None
    x_m: float | None = None
    cost: float | None = None
    terms: dict[str, float | None] = Field(default_factory=dict)
    tiles: list[Tile] = Field(default_factory=list)
    covered_share: float | None = None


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
        """Defect kind from the assessment description, else the rationale (see
        :mod:`culvert_vision.core.kinds`)."""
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
    #: Portal to portal (simulated or robot clock): until the robot is out at its exit portal;
    #: its floor is the walk through every frame and close-up to that portal at the base's
    #: speed plus a settle per close-up stop. Absent in runs before issue 26.
    field_time_s: float | None = None
    floor_s: float | None = None
    floor_walk_m: float | None = None
    exit: str | None = None

    @property
    def n_waypoints(self) -> int | None:
        if isinstance(self.waypoints, list):
            return len(self.waypoints)
        return self.waypoints


class FindingsFile(_Open):
    """The whole ``findings.json``."""

    # A Literal must spell the id out; test_runfolder checks it equals FINDINGS_SCHEMA.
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
        p = p / FINDINGS_JSON
    if not p.is_file():
        invalid = p.with_name(FINDINGS_INVALID_JSON)
        if invalid.is_file():
            raise FindingsError(
                f"{p}: not written because the mission's findings broke the contract (a bug; "
                f"please report it); the document is kept as {invalid}"
            )
        raise FindingsError(
            f"{p}: no findings.json here; is this a run folder (runs/<mission-id>/) of a mission "
            "that reached its report step?"
        )
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FindingsError(f"{p}: not readable as JSON ({exc})") from None
    return parse_findings(data, str(p))


def write_findings(run_dir: Path, doc: dict[str, Any]) -> Path:
    """Validate ``doc`` against the findings contract, then write ``findings.json`` atomically.

    An earlier attempt's ``findings.json`` is kept as ``findings.<status>-N.json``. An invalid
    document loses nothing: it is written to ``findings.invalid.json`` and
    :class:`FindingsWriteError` names each bad key (``findings.3.box: ...``)."""
    run = Path(run_dir)
    data = json_bytes(doc)
    try:
        parse_findings(json.loads(data), FINDINGS_JSON)
    except FindingsError as exc:
        aside = run / FINDINGS_INVALID_JSON
        set_aside(aside, "previous")
        atomic_write_bytes(aside, data)
        raise FindingsWriteError(
            f"{exc}\nthe document was kept as {aside}; findings.json was not written"
        ) from None
    path = run / FINDINGS_JSON
    if path.exists():
        try:
            old = str(json.loads(path.read_text())["summary"]["status"])
        except (ValueError, KeyError, TypeError):
            old = "previous"
        set_aside(path, old)
    atomic_write_bytes(path, data)
    return path
