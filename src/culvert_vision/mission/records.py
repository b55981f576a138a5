"""What the mission knows, as plain JSON-able frozen records (their codec is
:mod:`culvert_vision.runfolder.codec`).

Everything the controller decides on is one of these records, so that the journal can write it
and a resumed mission can read it back and fold it through the same pure transitions. Records
hold floats, strings, tuples and other records only (no numpy), angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

Point3 = tuple[float, float, float]


@dataclass(frozen=True)
class FrameRecord:
    """A camera-1 observation written to disk (paths relative to the run folder)."""

    waypoint: int
    x_m: float  # odometry x at capture
    path: str
    sha256: str
    depth_path: str | None
    depth_sha256: str | None
    truth_path: str | None
    stamp_s: float
    width: int
    height: int
    T_S_C1: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Hypothesis:
    """One parsed ROI of a proposal (the journal's copy of a ``RoiProposal``)."""

    box: tuple[float, float, float, float]
    rationale: str
    follow_up_probability: float
    confidence: float | None = None
    label: str | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ProposalRecord:
    """A proposer's answer for one waypoint. ``role`` is "primary" (the configured proposer)
    or "fallback" (the offline proposer after a failure)."""

    waypoint: int
    role: str
    backend: str
    model: str | None
    prompt: str | None
    box_format: str | None
    rois: tuple[Hypothesis, ...]
    failure_kind: str | None
    failure_message: str | None
    raw: str | None
    latency_s: float

    @property
    def ok(self) -> bool:
        return self.failure_kind is None


@dataclass(frozen=True)
class FitRecord:
    """The culvert section used at a waypoint; ``source`` is "fit", "previous" or "nominal"."""

    waypoint: int
    radius_m: float
    center_y_m: float
    center_z_m: float
    source: str
    rms_m: float | None = None
    arc_deg: float | None = None
    n_inliers: int | None = None
    warning: str | None = None
    water_z_m: float | None = None  # the standing water's surface (z_S), None when dry


@dataclass(frozen=True)
class Extent:
    """A wall patch in unrolled coordinates: x range and the arc [start, end] (rad, wall-angle
    convention, start in [0, 2 pi), end >= start, possibly past 2 pi when it wraps the crown)."""

    x_min_m: float
    x_max_m: float
    angle_start_rad: float
    angle_end_rad: float


@dataclass(frozen=True)
class RoiRecord:
    """A fused ROI: the hypothesis placed on the wall in the CCF."""

    id: str
    waypoint: int
    index: int
    hypothesis: Hypothesis
    outline_S: tuple[Point3, ...]
    center_S: Point3 | None
    extent: Extent | None
    size_m: tuple[float, float] | None
    clock_h: float | None
    depth_median_m: float | None
    warnings: tuple[str, ...] = ()

    @property
    def placed(self) -> bool:
        return self.extent is not None and len(self.outline_S) > 0


@dataclass(frozen=True)
class TileRecord:
    """One close-up of a tiled ROI (see ``planning.TileResult``): the unrolled patch it was
    planned for, the pose of the stop that images it, the share of the ROI's patch it covers
    and, when infeasible, why (gimbal limit, occlusion, range, tile limit)."""

    id: str
    feasible: bool
    reason: str | None
    pan_rad: float
    tilt_rad: float
    x_m: float
    extent: Extent
    covered_share: float


@dataclass(frozen=True)
class ViewpointRecord:
    """The plan for one ROI; a tiled ROI (no single pose frames it) has its ``tiles`` and the
    share of its patch they cover (``covered_share``)."""

    roi_id: str
    feasible: bool
    reason: str | None
    pan_rad: float
    tilt_rad: float
    x_m: float
    cost: float
    terms: dict[str, float] = field(default_factory=dict)
    tiles: tuple[TileRecord, ...] = ()
    covered_share: float | None = None


@dataclass(frozen=True)
class StopRecord:
    """One close-up: base at ``x_m``, gimbal at (pan, tilt), imaging ``roi_ids``."""

    id: str
    waypoint: int
    x_m: float
    pan_rad: float
    tilt_rad: float
    roi_ids: tuple[str, ...]


@dataclass(frozen=True)
class PlanRecord:
    waypoint: int
    viewpoints: tuple[ViewpointRecord, ...]
    stops: tuple[StopRecord, ...]


@dataclass(frozen=True)
class CaptureRecord:
    """A camera-2 close-up written to disk at a stop."""

    stop_id: str
    roi_ids: tuple[str, ...]
    path: str
    sha256: str
    truth_path: str | None
    pan_rad: float
    tilt_rad: float
    x_m: float
    stamp_s: float
    width: int
    height: int
    requested_pan_rad: float
    requested_tilt_rad: float
    T_S_C2: tuple[tuple[float, ...], ...]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class AssessmentRecord:
    roi_id: str
    role: str
    backend: str
    model: str | None
    prompt: str | None
    label: str | None
    description: str
    failure_kind: str | None
    failure_message: str | None
    raw: str | None
    latency_s: float

    @property
    def ok(self) -> bool:
        return self.failure_kind is None and self.label is not None
