"""``changes.json``: what changed since the inspection a revisit revisited (its schema and
its validated writer). Written by :func:`culvert_vision.report.changes.write_run_changes`.

One entry per known defect (``previous_finding``: its id in the earlier run, or an archive
track id; ``finding``: its id in this run; ``status``: grown, stable, shrunk, repaired or
not_revisited; the measurements before and after with their uncertainties, units in the keys;
the rule that decided), and one per new finding (``status: new``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from culvert_vision.runfolder.atomic import atomic_write_json

CHANGES_SCHEMA = "culvert-vision/changes/1"
CHANGES_JSON = "changes.json"

Status = Literal["grown", "stable", "shrunk", "repaired", "not_revisited", "new"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Measured(_Model):
    """A defect's measurement from one close-up (None: not measured)."""

    width_mm: float | None = None
    width_unc_mm: float | None = None
    length_mm: float | None = None
    length_unc_mm: float | None = None
    area_m2: float | None = None
    area_unc_m2: float | None = None
    gsd_mm: float | None = None
    condition_state: int | None = None
    closeup: str | None = None  # relative to its own run folder
    truncated: bool | None = None  # the outline runs off the close-up: sizes are lower bounds


class Delta(_Model):
    """after - before, with its 1-sigma uncertainty."""

    quantity: Literal["width_mm", "length_mm", "area_m2"]
    change: float
    unc: float
    relative: float | None = None


class Registration(_Model):
    offset_m: float
    offset_unc_m: float | None
    scale_error: float
    scale_unc: float | None
    method: str
    observations: int = Field(ge=0)
    used: int = Field(ge=0)


class Alignment(_Model):
    """The new close-up against the earlier one (phase correlation on the wall texture)."""

    shift_px: tuple[float, float]
    score: float
    stops_tried: int = Field(ge=1)


class ChangeEntry(_Model):
    previous_finding: str | None
    track: str | None = None  # the archive's track key (--revisit-archive)
    finding: str | None
    status: Status
    kind: str | None = None
    x_m: float | None = None
    clock: float | None = None
    before: Measured | None = None
    after: Measured | None = None
    deltas: list[Delta] = []
    rule: str
    condition_state_moved: str | None = None
    alignment: Alignment | None = None
    why: str | None = None  # not_revisited: why


class ChangesFile(_Model):
    schema_: Literal["culvert-vision/changes/1"] = Field(alias="schema")
    mission_id: str
    revisited: dict[str, Any]  # source, mission, date, culvert
    registration: Registration | None
    entries: list[ChangeEntry]
    summary: dict[str, int]


class ChangesError(ValueError):
    """A changes.json document that breaks its contract (the message names each key)."""


def parse_changes(doc: Any, where: str = CHANGES_JSON) -> ChangesFile:
    try:
        return ChangesFile.model_validate(doc)
    except ValidationError as exc:
        bad = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:8]
        )
        raise ChangesError(f"{where}: {bad}") from None


def write_changes(run_dir: str | Path, doc: dict[str, Any]) -> Path:
    """Validate, then write ``changes.json`` atomically (an invalid document is a bug)."""
    parse_changes(doc)
    path = Path(run_dir) / CHANGES_JSON
    atomic_write_json(path, doc)
    return path


def changes_schema() -> dict[str, Any]:
    """The JSON schema of ``changes.json``."""
    return ChangesFile.model_json_schema(by_alias=True)
