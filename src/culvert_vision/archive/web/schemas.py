"""The JSON API's bodies and replies as Pydantic models: FastAPI validates every body with
them (a missing or mistyped field is a 422 that names it) and the OpenAPI at ``/api/docs``
shows them. The services check what a model cannot (a verdict in the vocabulary, a score of
1-3, a manifest's limits) and say so with a 422 of their own.

Replies of the read pages (a culvert, an inspection, the metrics) name their main fields
and let the rest through as they are (``extra="allow"``): the pages' data is the services'
dicts, not a second copy of them."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt

#: A measured number: an int stays an int, a float a float (as the dicts hold them).
Num = int | float


class Open(BaseModel):
    """A reply that names its main fields and keeps every other one."""

    model_config = ConfigDict(extra="allow")


# -- the caller, culverts, inspections, metrics ----------------------------------------------
class Me(BaseModel):
    username: str
    role: str
    group: str | None
    csrf_token: str = Field(description="send it as X-CSRF-Token with every change")


class InspectionSummary(Open):
    id: int
    culvert_id: str
    seq: int
    mission_id: str | None
    run_name: str
    started_at: str | None
    n_findings: int
    labels: dict[str, int]
    track_counts: dict[str, int]


class CulvertRow(Open):
    id: str
    name: str
    asset_id: str | None
    owner: str | None
    length_m: Num | None
    diameter_m: Num | None
    inspections: int
    latest: InspectionSummary | None


class CulvertPage(Open):
    culvert: dict[str, Any]
    inspections: list[InspectionSummary]
    tracks: list[dict[str, Any]]


class InspectionPage(InspectionSummary):
    findings: list[dict[str, Any]]
    notes: list[Any]


class ReviewPage(Open):
    inspection: InspectionSummary
    scenes: list[dict[str, Any]]
    reviewed: int
    findings: int


class Metrics(Open):
    per_group: dict[str, Any]
    per_reviewer: dict[str, Any]
    overall: dict[str, Any]
    scenes: int
    per_scene: list[dict[str, Any]]
    scene_offset: int
    scene_limit: int
    next_offset: int | None
    prev_offset: int | None
    scope: dict[str, Any]


# -- reviews ---------------------------------------------------------------------------------
class ReviewIn(BaseModel):
    finding_id: StrictInt = Field(description="the finding's id (see /api/inspections/ID)")
    verdict: str
    description_score: int | str | None = None
    comment: str | None = ""


class ReviewChange(BaseModel):
    """What is given changes; what is left out keeps its value."""

    verdict: str | None = None
    description_score: int | str | None = None
    comment: str | None = None
    base_updated_at: str | None = Field(
        None,
        description="the review's updated_at the edit was made from: if it changed since, "
        "the edit is refused with 409 (another edit won) instead of overwriting it",
    )


class Review(BaseModel):
    id: int
    finding_id: int
    reviewer_id: int
    verdict: str
    description_score: int | None
    comment: str
    updated_at: str


class Deleted(BaseModel):
    deleted: int


class SceneReviewIn(BaseModel):
    inspection_id: StrictInt
    scene: str
    missed: StrictBool = Field(description="were significant defects missed in this scene?")
    comment: str | None = ""


class SceneReviewSaved(BaseModel):
    id: int
    inspection_id: int
    scene: str
    missed: bool
    comment: str


class SceneReview(SceneReviewSaved):
    reviewer_id: int
    updated_at: str


# -- admin -----------------------------------------------------------------------------------
class UserIn(BaseModel):
    username: str
    password: str
    role: str
    group: str | None = None
    display_name: str | None = None


class UserChange(BaseModel):
    """What is given changes (passwords: ``POST .../password``)."""

    model_config = ConfigDict(extra="forbid")

    role: str | None = None
    group: str | None = None
    display_name: str | None = None
    disabled: StrictBool | None = None


class PasswordIn(BaseModel):
    password: str


class TokenIn(BaseModel):
    name: str = Field(description="the robot's name, e.g. spot-01")


class UserOut(BaseModel):
    id: int
    username: str
    display_name: str | None
    role: str
    group: str | None
    disabled: bool
    created_at: str | None


class PasswordReset(BaseModel):
    id: int
    username: str
    password_reset: bool


class TokenOut(BaseModel):
    id: int
    name: str
    prefix: str
    role: str
    created_at: str | None
    last_used_at: str | None
    revoked_at: str | None


class NewToken(TokenOut):
    token: str = Field(description="the secret, shown this once")


class AuditRow(BaseModel):
    id: int
    at: str | None
    actor: str
    action: str
    target: str
    detail: Any


# -- push ------------------------------------------------------------------------------------
class ManifestEntry(BaseModel):
    path: str
    size: StrictInt
    sha256: str


class ManifestIn(BaseModel):
    """A run folder's files; the limits and paths are checked by the push staging."""

    run_name: str
    culvert_id: str
    files: list[ManifestEntry]


class PushStarted(BaseModel):
    push_id: str
    inspection_id: int | None
    imported: bool
    missing: list[str]
    present: list[str]
    mission_id: str | None = None
    partial: dict[str, int] | None = None


class FileStatus(BaseModel):
    path: str
    size: int
    received: int
    complete: bool


class FileReceived(BaseModel):
    path: str
    sha256: str
    received: int
    verified: bool


class PushImported(BaseModel):
    inspection_id: int
    created: bool
    notes: list[str]
    culvert_id: str
    mission_id: str | None
