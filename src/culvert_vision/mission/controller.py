"""The behaviour controller: a finite-state machine with pure transitions.

``step(state, event) -> (state, actions)`` is a pure function of frozen records: no I/O, no
clock, no randomness. The rim (:mod:`culvert_vision.mission.runner`) performs the actions on a
:class:`~culvert_vision.mission.hardware.Robot`, a proposer and an assessor, and feeds what
happened back as events. Because the state is a fold of the events, the journal of events is
enough to rebuild it: that is how a mission resumes (:func:`replay_events`).

The loop (paper III): at each waypoint capture camera-1, propose ROIs, fuse depth and fit the
culvert, merge ROIs already known from earlier waypoints (overlap in unrolled wall
coordinates), plan viewpoints, visit the stops in ascending x, then assess every ROI from its
close-ups and write the findings.

The robot's agenda is a deterministic function of the plans, never of when an answer arrived,
so a resumed or differently timed mission decides exactly the same (:func:`robot_agenda`).

Pipelining (beyond the paper): the VLM call (45-60 s) dominates the paper's loop, and the
robot cannot visit a waypoint's stops before its answer. Where the next frame is taken
decides what can overlap it:

* the frame of waypoint k is always taken AT x_k by default. Camera-1 does see 5-10 m ahead,
  but from 5 m further back the next segment's wall is seen at 5-10 m range and 4-7 deg of
  grazing incidence: about 0.1-0.2 m a pixel along the axis (10x worse than at 1-5 m), and the
  stereo depth error grows with the square of the range. A crack or a joint offset that the
  VLM finds at 2 m is a few pixels at 8 m, so proposals from there are worse proposals.
* ``next_frame="auto"`` (default): "peek" at waypoint k when the latest answer took
  ``peek_min_latency_s`` or more, else "on-the-way" (a fast, offline proposer does not pay for
  walking back).
* ``next_frame="peek"``: after frame k the robot walks on to x_{k+1}, takes frame
  k+1 there, and walks back for k's stops; the answer for k+1 runs during the walk back and
  the stops (about 60 s of robot work, which hides a 55 s call). Costs ~2 x spacing of
  walking per waypoint; the frames are exactly the paper's.
* ``next_frame="sweep"``: the frames of ``sweep_waypoints`` waypoints, then one ascending
  pass over all their stops: less walking back than peek for the same hidden latency.
* ``next_frame="on-the-way"``: frame k+1 is taken in passing at x_{k+1} - ``lookahead_m``
  among k's stops (no extra walking, but with lookahead_m > 0 a worse frame; with 0 it hides
  little, since k's stops lie before x_{k+1}).

Assessments run as soon as an ROI's close-ups exist, up to ``vlm_max_in_flight`` calls at a
time, leaving ``vlm_reserved_for_proposals`` of them to proposals while frames remain (the
robot waits on proposals, never on assessments). ``pipeline=False`` is the paper's loop: frame,
wait, stops, next waypoint, and one VLM call at a time with the assessments after the last
waypoint.

The exit (issue 26): ``exit="far"`` ends the robot's work with the walk out of the far portal,
the schedules above unchanged. ``exit="entrance"`` (most culverts under a canal are left by the
portal they were entered by) is "survey out, inspect back": every frame on the way out, taken
on the move where the rig allows (``frames_on_the_move``), their proposals in flight while the
robot walks, then every stop in descending x, the order the walk back meets them, and out of
the entrance. With ``need_ordered`` (every new mission) the work follows the walk back's
needs: the furthest frame's proposal first, slots held for the frames near the far end while
they are still to be taken, waypoints analysed and planned from the far end, and the walk back
starts as soon as no plan still to come can put a stop above it; without it (journals from
before) plans are made in waypoint order and the robot waits at the far end for the last.
``exit=None`` (runs before issue 26) ends where the last work ended.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from culvert_vision.geometry.wallpatch import WallPatch, patch_overlap
from culvert_vision.mission import revisit
from culvert_vision.mission.records import (
    AssessmentRecord,
    CaptureRecord,
    Extent,
    FitRecord,
    FrameRecord,
    PlanRecord,
    ProposalRecord,
    RoiRecord,
    StopRecord,
    ViewpointRecord,
)

#: "returning": the battery fell below the return threshold and the robot walks back to the
#: entrance portal; "returned": it is there, and the VLM work already started is finished before
#: the findings are written as "aborted: battery".
Phase = Literal["ready", "running", "finishing", "returning", "returned", "done", "interrupted"]


#: The ``next_frame`` policies (module docstring); ``--next-frame`` takes these.
NEXT_FRAME_POLICIES = ("auto", "on-the-way", "peek", "sweep")


@dataclass(frozen=True)
class MissionConfig:
    """What the controller needs to decide. Lengths in metres, angles in radians."""

    length_m: float
    waypoint_spacing_m: float = 5.0
    pipeline: bool = True
    lookahead_m: float = 0.0
    #: Next-frame policy when pipelining: "on-the-way" captures waypoint k+1's frame as the
    #: robot passes x_{k+1} - lookahead_m among waypoint k's stops; "peek" walks ahead to
    #: x_{k+1} first, captures there (the paper's viewpoint) and walks back for k's stops.
    next_frame: str = "auto"
    #: "auto": peek at waypoint k when the last answer took at least this long (walking ahead
    #: and back costs about 2 x spacing / speed: a fast proposer is better served on the way).
    peek_min_latency_s: float = 30.0
    #: The latency "auto" assumes before the first answer (the paper's VLM: 45-60 s).
    expected_latency_s: float = 45.0
    #: "sweep": take the frames of this many waypoints, then walk back and visit all their
    #: stops in one ascending pass.
    sweep_waypoints: int = 2
    merge_min_iou: float = 0.2  # unrolled-patch IoU at which a later sighting is the same ROI
    nominal_radius_m: float = 0.6
    nominal_center_y_m: float = 0.0
    nominal_center_z_m: float = 0.0
    vlm_max_in_flight: int = 4
    #: VLM slots an assessment may not take while frames are still to be captured: the robot
    #: waits on proposals, never on assessments (they can finish after the robot is out).
    vlm_reserved_for_proposals: int = 1
    vlm_max_consecutive_failures: int = 3
    #: Where the robot leaves the culvert: "far" (the portal at length_m), "entrance" (back
    #: out the way it came in: survey out, inspect back), or None: where the last work ended
    #: (missions before issue 26, whose journals must replay as they were flown).
    exit: str | None = None
    #: Take camera-1 frames without stopping (the rig's exposure and speed give a sharp frame
    #: and valid depth in motion: :func:`culvert_vision.geometry.rig.motion_check`).
    frames_on_the_move: bool = False
    #: Need-ordered work (issue 26): a free VLM slot goes to the proposal whose plan the
    #: robot's route needs soonest, and with an entrance exit the waypoints are analysed and
    #: planned from the far end, the order the walk back meets them (an earlier waypoint's
    #: sighting of a patch merges into the later, nearer one's). False: frames' proposals and
    #: plans in waypoint order (missions before it, whose journals must replay as flown).
    need_ordered: bool = False
    #: How far past its frame a waypoint's close-up stops can lie (the planner's travel
    #: window, ``planning.Travel.max_advance_m``): the walk back passes a place only once no
    #: plan still to come can put a stop above it.
    stop_reach_m: float = 10.0
    assess: bool = True
    seed: int = 0
    #: A revisit: the earlier inspection's known defects, imaged on purpose (mission.revisit).
    revisit: revisit.RevisitPlan | None = None

    def __post_init__(self) -> None:
        if not (self.length_m > 0 and math.isfinite(self.length_m)):
            raise ValueError(f"length_m must be a positive number of metres, got {self.length_m}")
        if not self.waypoint_spacing_m > 0:
            raise ValueError(f"waypoint_spacing_m must be > 0, got {self.waypoint_spacing_m}")
        if not 0 <= self.lookahead_m < self.waypoint_spacing_m:
            raise ValueError(
                f"lookahead_m must be in [0, waypoint spacing {self.waypoint_spacing_m}), got "
                f"{self.lookahead_m}: a frame taken a whole spacing early is the previous frame"
            )
        if self.next_frame not in NEXT_FRAME_POLICIES:
            raise ValueError(
                "next_frame must be 'auto', 'on-the-way', 'peek' or 'sweep', "
                f"got {self.next_frame!r}"
            )
        if self.sweep_waypoints < 1:
            raise ValueError(f"sweep_waypoints must be >= 1, got {self.sweep_waypoints}")
        if self.vlm_max_in_flight < 1:
            raise ValueError(f"vlm_max_in_flight must be >= 1, got {self.vlm_max_in_flight}")
        if self.vlm_reserved_for_proposals < 0:
            raise ValueError(
                f"vlm_reserved_for_proposals must be >= 0, got {self.vlm_reserved_for_proposals}"
            )
        if self.exit not in (None, "far", "entrance"):
            raise ValueError(f"exit must be 'far' or 'entrance', got {self.exit!r}")
        if not self.stop_reach_m >= 0:
            raise ValueError(f"stop_reach_m must be >= 0, got {self.stop_reach_m}")

    @property
    def waypoints_m(self) -> tuple[float, ...]:
        """Waypoint x positions: 0, N, 2N, ... up to (not past) the culvert length."""
        n = math.floor(self.length_m / self.waypoint_spacing_m + 1e-9)
        xs = [round(k * self.waypoint_spacing_m, 9) for k in range(n + 1)]
        return tuple(x for x in xs if x < self.length_m - 1e-9) or (0.0,)

    def capture_x(self, k: int) -> float:
        """Where waypoint k's camera-1 frame is captured."""
        x = self.waypoints_m[k]
        if self.pipeline and k > 0 and self.next_frame in ("on-the-way", "auto"):
            return max(self.waypoints_m[k - 1], x - self.lookahead_m)
        return x

    @property
    def plans_from_far_end(self) -> bool:
        """Whether waypoints are analysed and planned from the far end (:attr:`need_ordered`
        with the survey-out-inspect-back schedule)."""
        return (
            self.need_ordered and self.pipeline and self.exit == "entrance" and self.revisit is None
        )

    @property
    def plan_order(self) -> tuple[int, ...]:
        """The order waypoints are analysed and planned in: merging a waypoint's sightings
        into those of the waypoints planned before it depends on it."""
        n = len(self.waypoints_m)
        return tuple(range(n - 1, -1, -1)) if self.plans_from_far_end else tuple(range(n))

    @property
    def exit_x_m(self) -> float | None:
        """Where the exit portal is (the robot starts at the entrance, x = 0)."""
        return {"far": self.length_m, "entrance": 0.0}.get(self.exit or "")

    @property
    def effective_max_in_flight(self) -> int:
        # Without pipelining the paper's loop makes one VLM call at a time.
        return self.vlm_max_in_flight if self.pipeline else 1


# -- events (inputs) -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Start:
    pass


@dataclass(frozen=True)
class Resumed:
    """A new process took over from the journal; whatever was in flight is done again."""

    note: str = ""


@dataclass(frozen=True)
class FrameCaptured:
    frame: FrameRecord


@dataclass(frozen=True)
class ProposalReady:
    proposal: ProposalRecord


@dataclass(frozen=True)
class Analysed:
    waypoint: int
    fit: FitRecord
    rois: tuple[RoiRecord, ...]


@dataclass(frozen=True)
class Planned:
    plan: PlanRecord


@dataclass(frozen=True)
class StopVisited:
    capture: CaptureRecord


@dataclass(frozen=True)
class AssessmentReady:
    assessment: AssessmentRecord


@dataclass(frozen=True)
class HardwareFaulted:
    device: str
    message: str
    action: str


@dataclass(frozen=True)
class FindingsWritten:
    status: str
    path: str


@dataclass(frozen=True)
class BatteryLow:
    """The base's battery read below the profile's return threshold, between robot actions."""

    percent: float
    threshold_percent: float
    x_m: float


@dataclass(frozen=True)
class Registered:
    """A revisit's odometry registered against the earlier run after a waypoint's frame."""

    registration: revisit.RegistrationRecord


@dataclass(frozen=True)
class KnownChecked:
    """A known defect's close-up compared with the earlier one."""

    check: revisit.KnownCheck


@dataclass(frozen=True)
class ReturnedToPortal:
    """The robot walked back to the entrance portal (``x_m`` is where odometry says it is)."""

    x_m: float


@dataclass(frozen=True)
class LeftCulvert:
    """The robot's work is done and it is out at its exit portal (``x_m`` from odometry)."""

    x_m: float


Event = (
    Start
    | Resumed
    | FrameCaptured
    | ProposalReady
    | Analysed
    | Planned
    | StopVisited
    | AssessmentReady
    | HardwareFaulted
    | FindingsWritten
    | BatteryLow
    | ReturnedToPortal
    | LeftCulvert
    | Registered
    | KnownChecked
)
EVENT_TYPES: dict[str, type] = {
    t.__name__: t
    for t in (
        Start,
        Resumed,
        FrameCaptured,
        ProposalReady,
        Analysed,
        Planned,
        StopVisited,
        AssessmentReady,
        HardwareFaulted,
        FindingsWritten,
        BatteryLow,
        ReturnedToPortal,
        LeftCulvert,
        Registered,
        KnownChecked,
    )
}


# -- actions (outputs) ---------------------------------------------------------------------------


@dataclass(frozen=True)
class CaptureFrame:
    """Robot: walk to ``x_m``, flood light on, capture camera-1, flood light off; with
    ``on_the_move`` the robot walks through ``x_m`` and captures there without stopping."""

    key: str
    waypoint: int
    x_m: float
    on_the_move: bool = False


@dataclass(frozen=True)
class VisitStop:
    """Robot: walk to the stop, point the gimbal, inspection light on, settle, capture camera-2,
    light off. One restartable unit: a fault inside it repeats the whole visit on resume."""

    key: str
    stop: StopRecord


@dataclass(frozen=True)
class RequestProposal:
    """VLM (background): propose ROIs for waypoint k's frame with the primary or fallback."""

    key: str
    waypoint: int
    role: str


@dataclass(frozen=True)
class Analyse:
    """Compute: fit the culvert in waypoint k's depth (``fallback`` when the fit fails) and
    fuse the accepted proposal's boxes."""

    key: str
    waypoint: int
    fallback: FitRecord


@dataclass(frozen=True)
class PlanViewpoints:
    """Compute: plan camera-2 viewpoints for the ROIs (new ones only, merged ones excluded)."""

    key: str
    waypoint: int
    x_m: float
    fit: FitRecord
    rois: tuple[RoiRecord, ...]


@dataclass(frozen=True)
class RequestAssessment:
    """VLM (background): assess an ROI from the close-ups of ``stop_ids``."""

    key: str
    roi_id: str
    role: str
    stop_ids: tuple[str, ...]


@dataclass(frozen=True)
class SafeState:
    key: str
    reason: str


@dataclass(frozen=True)
class WriteFindings:
    key: str
    status: str


@dataclass(frozen=True)
class Register:
    """Compute (revisit): register waypoint k's frame against the earlier run's."""

    key: str
    waypoint: int


@dataclass(frozen=True)
class CheckKnown:
    """Compute (revisit): compare a known defect's new close-up with the earlier one."""

    key: str
    roi_id: str
    stop_id: str


@dataclass(frozen=True)
class ReturnToPortal:
    """Robot: lights off, gimbal to neutral, walk back to the entrance portal (``x_m``)."""

    key: str
    x_m: float
    reason: str


@dataclass(frozen=True)
class LeaveCulvert:
    """Robot: lights off, gimbal to neutral, walk out to the exit portal (``x_m``)."""

    key: str
    x_m: float


Action = (
    CaptureFrame
    | VisitStop
    | RequestProposal
    | Analyse
    | PlanViewpoints
    | RequestAssessment
    | SafeState
    | WriteFindings
    | ReturnToPortal
    | LeaveCulvert
    | Register
    | CheckKnown
)
ROBOT_ACTIONS = (CaptureFrame, VisitStop, ReturnToPortal, LeaveCulvert)
VLM_ACTIONS = (RequestProposal, RequestAssessment)


# -- state ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MissionState:
    """Everything the controller knows. Dicts are never mutated: transitions copy them."""

    config: MissionConfig
    phase: Phase = "ready"
    frames: dict[int, FrameRecord] = field(default_factory=dict)
    proposal_attempts: dict[int, tuple[ProposalRecord, ...]] = field(default_factory=dict)
    proposals: dict[int, ProposalRecord] = field(default_factory=dict)  # accepted
    fits: dict[int, FitRecord] = field(default_factory=dict)
    rois: dict[str, RoiRecord] = field(default_factory=dict)
    merged_into: dict[str, str] = field(default_factory=dict)  # merged roi id -> primary id
    plans: dict[int, PlanRecord] = field(default_factory=dict)
    captures: dict[str, CaptureRecord] = field(default_factory=dict)  # by stop id
    assessment_attempts: dict[str, tuple[AssessmentRecord, ...]] = field(default_factory=dict)
    assessments: dict[str, AssessmentRecord] = field(default_factory=dict)  # final, by roi id
    in_flight: tuple[str, ...] = ()  # keys of actions emitted and not yet answered
    vlm_failures_in_row: int = 0
    vlm_disabled: bool = False
    fault: HardwareFaulted | None = None
    findings_status: str | None = None
    abort_reason: str | None = None  # why the mission ended early but orderly ("battery")
    exited: bool = False  # out at the exit portal (MissionConfig.exit)
    warnings: tuple[str, ...] = ()
    # revisits (mission.revisit): registrations by waypoint, known defects' base stops and
    # the checks of their close-ups, by ROI id
    registrations: dict[int, revisit.RegistrationRecord] = field(default_factory=dict)
    known_stops: dict[str, StopRecord] = field(default_factory=dict)
    known_checks: dict[str, tuple[revisit.KnownCheck, ...]] = field(default_factory=dict)

    @property
    def n_waypoints(self) -> int:
        return len(self.config.waypoints_m)

    def primary_rois(self) -> list[RoiRecord]:
        """ROIs that are findings of their own (not merged into an earlier one), in id order."""
        return [r for r in self.rois.values() if r.id not in self.merged_into]

    def viewpoint(self, roi_id: str) -> ViewpointRecord | None:
        if roi_id in self.known_stops:
            return revisit.known_viewpoint(self, roi_id)
        return _viewpoint_in(self.plans, self.rois[roi_id])

    def stops_for(self, roi_id: str) -> list[StopRecord]:
        if roi_id in self.known_stops:
            return revisit.known_stops_for(self, roi_id)
        plan = self.plans.get(self.rois[roi_id].waypoint)
        if plan is None:
            return []
        return [s for s in plan.stops if roi_id in s.roi_ids]


def _viewpoint_in(plans: dict[int, PlanRecord], r: RoiRecord) -> ViewpointRecord | None:
    plan = plans.get(r.waypoint)
    if plan is None:
        return None
    return next((v for v in plan.viewpoints if v.roi_id == r.id), None)


def initial_state(config: MissionConfig) -> MissionState:
    return MissionState(config=config)


def stop_key(stop_id: str) -> str:
    return f"visit:{stop_id}"


def frame_key(k: int) -> str:
    return f"frame:W{k:02d}"


def proposal_key(k: int, role: str) -> str:
    return f"propose:W{k:02d}:{role}"


def assessment_key(roi_id: str, role: str) -> str:
    return f"assess:{roi_id}:{role}"


def roi_id(waypoint: int, index: int) -> str:
    return f"W{waypoint:02d}-R{index + 1}"


# -- geometry of merging (pure) ------------------------------------------------------------------


def same_patch(a: Extent, b: Extent, min_iou: float) -> float:
    """How strongly two sightings are the same wall patch (0 = not): their IoU when it reaches
    ``min_iou``, or a contained patch (>= 60 % inside) at most 5 x smaller; a patch inflated by
    a far, grazing view must not swallow every patch near it."""
    pa, pb = WallPatch.of_extent(a), WallPatch.of_extent(b)
    iou, inside = patch_overlap(pa, pb)
    if iou >= min_iou:
        return iou
    ratio = max(pa.area, pb.area) / max(min(pa.area, pb.area), 1e-9)
    if inside >= 0.6 and ratio <= 5.0:
        return 0.5 * inside
    return 0.0


def find_merge(
    new: RoiRecord, known: Iterable[RoiRecord], min_iou: float, *, earlier_only: bool = True
) -> str | None:
    """The id of the earlier ROI that ``new`` sees again (strongest match), or None; with
    ``earlier_only=False`` any ROI of ``known`` from another waypoint (the caller chose them:
    those planned before ``new``'s waypoint)."""
    if new.extent is None:
        return None
    best_id, best = None, 0.0
    for r in known:
        if r.extent is None or r.waypoint == new.waypoint:
            continue
        if earlier_only and r.waypoint > new.waypoint:
            continue
        score = same_patch(new.extent, r.extent, min_iou)
        if score > best:
            best_id, best = r.id, score
    return best_id


# -- the agenda ----------------------------------------------------------------------------------

AgendaItem = tuple[str, Any]  # ("frame", k) | ("stop", StopRecord) | ("wait", k) | ("exit", x)

EXIT_KEY = "exit:portal"


def robot_agenda(state: MissionState) -> list[AgendaItem]:
    """The robot's work in order, as far as it is known: frames and stops, ending with
    ("wait", k) where waypoint k's plan is still missing, else with the walk out to the exit
    portal (when the config names one). A pure function of the config and the plans, so
    answers arriving earlier or later never change the order."""
    cfg = state.config
    if cfg.pipeline and cfg.exit == "entrance":
        items = _survey_out_inspect_back(state)
    else:
        items = _inspection_agenda(state)
    x_exit = cfg.exit_x_m
    if x_exit is not None and not (items and items[-1][0] == "wait"):
        items.append(("exit", x_exit))
    return items


def _survey_out_inspect_back(state: MissionState) -> list[AgendaItem]:
    """Exit at the entrance: every frame on the way out (their proposals in flight while the
    robot walks), then every stop on the way back in the order the walk meets them (descending
    x). With plans in waypoint order the walk back meets the far waypoints first, so it starts
    once the last plan is in: the robot waits at the far end. With plans from the far end
    (:attr:`MissionConfig.plans_from_far_end`) it walks down as far as no plan still to come
    can put a stop above it (``stop_reach_m`` past that waypoint's frame) and waits there."""
    cfg = state.config
    n = state.n_waypoints
    items: list[AgendaItem] = [("frame", k) for k in range(n)]
    missing = next((k for k in cfg.plan_order if k not in state.plans), None)
    stops = (s for p in state.plans.values() for s in p.stops)
    if missing is not None and not cfg.plans_from_far_end:
        items.append(("wait", missing))
        return items
    horizon = -math.inf
    if missing is not None:  # plans from the far end: every waypoint up to ``missing`` is to come
        f = state.frames.get(missing)  # plans start from where the frame was taken
        horizon = (f.x_m if f is not None else cfg.capture_x(missing)) + cfg.stop_reach_m
    items += [("stop", s) for s in sorted(stops, key=lambda s: (-s.x_m, s.id)) if s.x_m > horizon]
    if missing is not None:
        items.append(("wait", missing))
    return items


def _inspection_agenda(state: MissionState) -> list[AgendaItem]:
    """Frames and stops waypoint by waypoint, in the next-frame policy's order."""
    cfg = state.config
    n = state.n_waypoints
    items: list[AgendaItem] = []
    if cfg.revisit is not None:
        return revisit.revisit_agenda(state)
    if cfg.pipeline and cfg.next_frame == "sweep":
        return _sweep_agenda(state)
    for k in range(n):
        if k == 0 or not cfg.pipeline:
            items.append(("frame", k))
        peek = cfg.pipeline and _peeks(state, k)
        if peek and k + 1 < n:
            # The next frame does not depend on this waypoint's answer: take it first.
            items.append(("frame", k + 1))
        plan = state.plans.get(k)
        if plan is None:
            items.append(("wait", k))
            return items
        stops = sorted(plan.stops, key=lambda s: (s.x_m, s.id))
        if cfg.pipeline and k + 1 < n and not peek:
            c = cfg.capture_x(k + 1)
            items += [("stop", s) for s in stops if s.x_m < c]
            items.append(("frame", k + 1))
            items += [("stop", s) for s in stops if s.x_m >= c]
        else:
            items += [("stop", s) for s in stops]
    return items


def _peeks(state: MissionState, k: int) -> bool:
    """Whether waypoint k walks ahead for the next frame: always with "peek"; with "auto" when
    the latest answer before k (journaled, so a resume decides the same) was slow enough."""
    cfg = state.config
    if cfg.next_frame == "peek":
        return True
    if cfg.next_frame != "auto":
        return False
    earlier = [j for j in state.proposals if j < k]
    latency = state.proposals[max(earlier)].latency_s if earlier else cfg.expected_latency_s
    return latency >= cfg.peek_min_latency_s


def _sweep_agenda(state: MissionState) -> list[AgendaItem]:
    """Blocks of ``sweep_waypoints`` waypoints: all their frames, then their stops in one
    ascending pass; a waypoint's stops below the next frame's x go before its plan is needed."""
    cfg = state.config
    n, m = state.n_waypoints, cfg.sweep_waypoints
    items: list[AgendaItem] = []
    for b in range(0, n, m):
        block = list(range(b, min(b + m, n)))
        items += [("frame", k) for k in block]
        pending: list[StopRecord] = []
        for j, k in enumerate(block):
            plan = state.plans.get(k)
            if plan is None:
                items.append(("wait", k))
                return items
            pending += plan.stops
            # Stops of the next waypoint lie past its frame (less the planner's reverse
            # tolerance): what is below that can go now.
            nxt = cfg.waypoints_m[block[j + 1]] - 0.5 if j + 1 < len(block) else math.inf
            now = sorted((s for s in pending if s.x_m < nxt), key=lambda s: (s.x_m, s.id))
            items += [("stop", s) for s in now]
            pending = [s for s in pending if s.x_m >= nxt]
    return items


def _item_done(state: MissionState, item: AgendaItem) -> bool:
    kind, val = item
    if kind == "frame":
        return val in state.frames
    if kind == "stop":
        return val.id in state.captures
    if kind == "exit":
        return state.exited
    return False


def next_robot_item(state: MissionState) -> AgendaItem | None:
    """The first agenda item not done yet (None when the robot's work is complete)."""
    for item in robot_agenda(state):
        if not _item_done(state, item):
            return item
    return None


# -- transitions ---------------------------------------------------------------------------------


def _replace(state: MissionState, **changes: Any) -> MissionState:
    return dataclasses.replace(state, **changes)


def _done(state: MissionState, key: str, **changes: Any) -> MissionState:
    """The state with ``changes`` and the work ``key`` no longer in flight."""
    return _replace(state, in_flight=_without(state.in_flight, key), **changes)


def _without(keys: tuple[str, ...], key: str) -> tuple[str, ...]:
    return tuple(k for k in keys if k != key)


def _roi_ready_for_assessment(state: MissionState, rid: str) -> tuple[str, ...] | None:
    """Stop ids whose close-ups an ROI is assessed with, once all are captured; None while
    some are still to come or when it has none (not placed, merged, infeasible)."""
    if rid in state.merged_into:
        return None
    if rid in state.known_stops and revisit.pending_checks(state, rid):
        return None  # its close-up is still being compared (a search may follow)
    stops = state.stops_for(rid)
    if not stops or any(s.id not in state.captures for s in stops):
        return None
    return tuple(s.id for s in stops)


def _walks_on_past(state: MissionState, item: AgendaItem, x_m: float) -> bool:
    """Whether the robot's next work after ``item`` lies further on in +x: only then does it
    walk through ``x_m`` (it stops to turn round, or to wait for a plan, anyway)."""
    agenda = robot_agenda(state)
    i = next((j for j, it in enumerate(agenda) if it is item or it == item), None)
    if i is None or i + 1 >= len(agenda):
        return False
    kind, val = agenda[i + 1]
    if kind == "frame":
        nxt = state.config.capture_x(val)
    elif kind == "stop":
        nxt = val.x_m
    elif kind == "exit":
        nxt = float(val)
    else:  # a wait: the robot stands there
        return False
    return bool(nxt > x_m + 1e-6)


#: Key prefixes of robot work (one at a time).
ROBOT_KEYS = ("frame:", "visit:", "exit:")


def _vlm_in_flight(in_flight: list[str]) -> int:
    return sum(1 for k in in_flight if k.startswith(("propose:", "assess:")))


def _robot_action(
    state: MissionState, item: AgendaItem | None, in_flight: list[str]
) -> list[Action]:
    """The robot: one action at a time, strictly in agenda order."""
    if item is None or any(k.startswith(ROBOT_KEYS) for k in in_flight):
        return []
    kind, val = item
    if kind == "frame":
        cfg = state.config
        x = cfg.capture_x(val)
        on_move = cfg.frames_on_the_move and _walks_on_past(state, item, x)
        action: Action = CaptureFrame(frame_key(val), val, x, on_move)
    elif kind == "stop":
        action = VisitStop(stop_key(val.id), val)
    elif kind == "exit":
        action = LeaveCulvert(EXIT_KEY, float(val))
    else:
        return []
    in_flight.append(action.key)
    return [action]


def _compute_action(state: MissionState, in_flight: list[str]) -> list[Action]:
    """Analyse and plan waypoints strictly in the config's plan order (merging depends on
    the order)."""
    if any(k.startswith(("analyse:", "plan:")) for k in in_flight):
        return []
    for k in state.config.plan_order:
        if k in state.plans:
            continue
        action: Action
        if k in state.proposals and k not in state.fits:
            action = Analyse(f"analyse:W{k:02d}", k, _fallback_fit(state, k))
        elif k in state.fits:  # analysed, the plan lost to a fault or a kill: plan again
            action = _plan_action(state, k)
        else:
            return []
        in_flight.append(action.key)
        return [action]
    return []


def _proposal_requests(state: MissionState, in_flight: list[str]) -> list[Action]:
    """Proposals for the frames without one (the robot waits on them), within the VLM's
    concurrency, the one whose plan comes first in the plan order first (with plans from the
    far end: the frame taken furthest out, which the walk back needs first); the fallback once
    the primary failed there or the VLM is disabled."""
    actions: list[Action] = []
    n_slots = state.config.effective_max_in_flight
    first = _first_needed(state)
    for k in (j for j in state.config.plan_order if j in state.frames):
        if k in state.proposals or _proposing(k, in_flight):
            continue
        if _vlm_in_flight(in_flight) >= n_slots:
            break
        held = [j for j in first if j not in state.proposals and not _proposing(j, in_flight)]
        if k not in first and _vlm_in_flight(in_flight) + min(n_slots - 1, len(held)) >= n_slots:
            continue  # the slot is held for a frame still to be taken that is needed sooner
        attempts = state.proposal_attempts.get(k, ())
        role = (
            "fallback"
            if (state.vlm_disabled or any(a.role == "primary" for a in attempts))
            else "primary"
        )
        key = proposal_key(k, role)
        actions.append(RequestProposal(key, k, role))
        in_flight.append(key)
    return actions


def _proposing(k: int, in_flight: list[str]) -> bool:
    return any(f.startswith(f"propose:W{k:02d}:") for f in in_flight)


def _first_needed(state: MissionState) -> tuple[int, ...]:
    """With plans from the far end, while frames are still to be taken: the waypoints whose
    plans the walk back needs before it can start (the last frame's, and every one whose stops
    can reach it). A VLM slot is held for each of them (all but one slot at most), so that
    their answers start the moment their frames are taken instead of queueing behind nearer
    frames' calls, which the walk back needs last."""
    cfg = state.config
    if not cfg.plans_from_far_end or len(state.frames) >= state.n_waypoints:
        return ()
    xs = cfg.waypoints_m
    return tuple(k for k in cfg.plan_order if xs[k] + cfg.stop_reach_m >= xs[-1])


def _assessment_requests(
    state: MissionState, in_flight: list[str], reserve: int = 0
) -> list[Action]:
    """Assessments of the ROIs whose close-ups are all taken, within what the proposals left
    of the VLM's concurrency; the fallback after a failed primary."""
    actions: list[Action] = []
    # the slots kept for proposals while frames remain, and a revisit's (``reserve``) while
    # proposals are pending: the tighter of the two
    limit = min(_assessment_slots(state), state.config.effective_max_in_flight - reserve)
    for rid in sorted(state.rois):
        if rid in state.assessments or any(f.startswith(f"assess:{rid}:") for f in in_flight):
            continue
        stop_ids = _roi_ready_for_assessment(state, rid)
        if stop_ids is None:
            continue
        if _vlm_in_flight(in_flight) >= limit:
            break
        role = "fallback" if state.assessment_attempts.get(rid) else "primary"
        key = assessment_key(rid, role)
        actions.append(RequestAssessment(key, rid, role, stop_ids))
        in_flight.append(key)
    return actions


def _assessment_slots(state: MissionState) -> int:
    """VLM slots assessments may fill: all of them once every frame is taken, else all but
    the ones reserved for proposals (at least one slot stays open to assessments)."""
    cfg = state.config
    n = cfg.effective_max_in_flight
    if len(state.frames) >= state.n_waypoints:
        return n
    return n - min(cfg.vlm_reserved_for_proposals, n - 1)


def _schedule(state: MissionState) -> tuple[MissionState, list[Action]]:
    """Decide what to start now, given what is done and what is in flight: robot, compute,
    proposals, assessments (after the robot is done unless pipelined), then the findings."""
    if state.phase not in ("running", "returned"):
        return state, []
    cfg = state.config
    in_flight = list(state.in_flight)
    # Back at the portal on a low battery: no more robot work, the rest goes on.
    item = next_robot_item(state) if state.phase == "running" else None
    robot_done = item is None
    actions = _robot_action(state, item, in_flight)
    actions += _compute_action(state, in_flight)
    if cfg.revisit is not None:
        actions += _revisit_actions(state, in_flight)
    actions += _proposal_requests(state, in_flight)
    if cfg.assess and (cfg.pipeline or robot_done):
        actions += _assessment_requests(state, in_flight, revisit.proposal_reserve(state))
    state = _replace(state, in_flight=tuple(in_flight))
    if robot_done and not in_flight and _all_assessed(state):
        status = "completed" if state.abort_reason is None else f"aborted: {state.abort_reason}"
        key = f"findings:{status}"
        state = _replace(state, phase="finishing", in_flight=(key,))
        actions.append(WriteFindings(key, status))
    return state, actions


def _revisit_actions(state: MissionState, in_flight: list[str]) -> list[Action]:
    """Register each frame in order, and check each known close-up, once."""
    actions: list[Action] = []
    todo = [k for k in sorted(state.frames) if k not in state.registrations]
    if todo and not any(k.startswith("register:") for k in in_flight):
        key = f"register:W{todo[0]:02d}"
        actions.append(Register(key, todo[0]))
    for rid, sid in revisit.pending_checks(state):
        key = f"check:{sid}"
        if key not in in_flight:
            actions.append(CheckKnown(key, rid, sid))
    in_flight += [a.key for a in actions]
    return actions


def _all_assessed(state: MissionState) -> bool:
    if not state.config.assess:
        return True
    return all(
        rid in state.assessments or _roi_ready_for_assessment(state, rid) is None
        for rid in state.rois
    )


def _plan_action(state: MissionState, k: int) -> PlanViewpoints:
    """Plan waypoint k's new ROIs: placed, and not merged into an earlier sighting."""
    new = tuple(
        r
        for r in state.rois.values()
        if r.waypoint == k and r.placed and r.id not in state.merged_into
    )
    # Plan from where the frame was taken (odometry): the planner's travel window starts
    # there, and with an early (on-the-way) frame that is before the waypoint.
    x_plan = state.frames[k].x_m if k in state.frames else state.config.waypoints_m[k]
    return PlanViewpoints(
        f"plan:W{k:02d}", k, x_plan, state.fits[k], tuple(sorted(new, key=lambda r: r.index))
    )


def _fallback_fit(state: MissionState, k: int) -> FitRecord:
    """The last good fit analysed before waypoint k, else the configured nominal section."""
    order = state.config.plan_order
    for j in reversed(order[: order.index(k)]):
        f = state.fits.get(j)
        if f is not None and f.source == "fit":
            return FitRecord(k, f.radius_m, f.center_y_m, f.center_z_m, "previous")
    c = state.config
    return FitRecord(k, c.nominal_radius_m, c.nominal_center_y_m, c.nominal_center_z_m, "nominal")


# -- the transitions, one per event ------------------------------------------------------------
Transition = tuple[MissionState, list[Action]]


def _on_start(state: MissionState, event: Start) -> Transition:
    if state.phase != "ready":
        raise ValueError(f"Start in phase {state.phase!r}: a mission starts once")
    return _replace(state, phase="running"), []


def _on_resumed(state: MissionState, event: Resumed) -> Transition:
    if state.phase == "done":
        return state, []
    # Whatever was in flight died with the old process: schedule it again.
    return _replace(
        state, phase="running", in_flight=(), fault=None, findings_status=None, abort_reason=None
    ), []


def _on_fault(state: MissionState, event: HardwareFaulted) -> Transition:
    if state.phase in ("done", "interrupted"):
        return state, []
    w = f"hardware fault on {event.device} during {event.action}: {event.message}"
    key = "findings:interrupted"
    state = _replace(
        state, phase="interrupted", fault=event, in_flight=(key,), warnings=(*state.warnings, w)
    )
    return state, [SafeState("safe", w), WriteFindings(key, "interrupted")]


def _on_battery_low(state: MissionState, event: BatteryLow) -> Transition:
    """Stop inspecting and walk back to the portal; what is captured is still assessed."""
    if state.phase != "running":
        return state, []
    w = (
        f"battery at {event.percent:.0f} % at x = {event.x_m:.1f} m, below the return threshold "
        f"{event.threshold_percent:.0f} %: inspection stopped, returning to the entrance portal"
    )
    key = "return:portal"
    in_flight = (*(k for k in state.in_flight if not k.startswith(ROBOT_KEYS)), key)
    state = _replace(
        state,
        phase="returning",
        abort_reason="battery",
        in_flight=in_flight,
        warnings=(*state.warnings, w),
    )
    return state, [ReturnToPortal(key, 0.0, w)]


def _on_returned(state: MissionState, event: ReturnedToPortal) -> Transition:
    if state.phase != "returning":
        return state, []
    return _done(state, "return:portal", phase="returned"), []


def _on_left_culvert(state: MissionState, event: LeftCulvert) -> Transition:
    return _done(state, EXIT_KEY, exited=True), []


def _on_findings_written(state: MissionState, event: FindingsWritten) -> Transition:
    phase: Phase = "done" if event.status == "completed" else "interrupted"
    return _replace(state, phase=phase, findings_status=event.status, in_flight=()), []


def _on_frame(state: MissionState, event: FrameCaptured) -> Transition:
    f = event.frame
    return _done(state, frame_key(f.waypoint), frames={**state.frames, f.waypoint: f}), []


def _on_proposal(state: MissionState, event: ProposalReady) -> Transition:
    """Accept a proposal (or record its failure); count the primary's failures in a row and
    switch to the offline proposer after too many. A failed fallback leaves no ROIs."""
    p = event.proposal
    k = p.waypoint
    warnings = list(state.warnings)
    fails, disabled = state.vlm_failures_in_row, state.vlm_disabled
    accepted = dict(state.proposals)
    if p.role == "primary":
        fails = 0 if p.ok else fails + 1
        if fails >= state.config.vlm_max_consecutive_failures and not disabled:
            disabled = True
            warnings.append(
                f"VLM failed {fails} times in a row: using the offline proposer from W{k:02d} on"
            )
    if p.ok:
        accepted[k] = p
    else:
        warnings.append(
            f"W{k:02d}: {p.role} proposer {p.backend} failed "
            f"({p.failure_kind}): {p.failure_message}"
        )
        if p.role == "fallback":  # nothing left to ask: the waypoint has no ROIs
            accepted[k] = dataclasses.replace(p, rois=())
    return _done(
        state,
        proposal_key(k, p.role),
        proposal_attempts={**state.proposal_attempts, k: (*state.proposal_attempts.get(k, ()), p)},
        proposals=accepted,
        vlm_failures_in_row=fails,
        vlm_disabled=disabled,
        warnings=tuple(warnings),
    ), []


def _merge_sightings(
    state: MissionState, k: int, sightings: Sequence[RoiRecord]
) -> tuple[dict[str, RoiRecord], dict[str, str], list[RoiRecord]]:
    """Fold waypoint k's ROIs into the known ones: (all ROIs, merged_into, the new primaries
    that need a plan). "Earlier" is earlier in the plan order (the far end first when
    :attr:`MissionConfig.plans_from_far_end`). A sighting of an earlier ROI whose viewpoint
    is feasible merges into it (not visited twice); one of an earlier ROI that could not be
    imaged takes it over."""
    rois = dict(state.rois)
    merged = dict(state.merged_into)
    new: list[RoiRecord] = []
    known = [rois[i] for i in state.known_stops]
    order = state.config.plan_order
    before = set(order[: order.index(k)])  # the waypoints planned before k
    for r in sightings:
        rois[r.id] = r
        kid = revisit.match_known(r, known, state.config.merge_min_iou) if known else None
        if kid is not None:  # a known defect seen again: imaged on purpose, not new
            merged[r.id] = kid
            continue
        primaries = [
            rois[i]
            for i in rois
            if i not in merged and i not in state.known_stops and rois[i].waypoint in before
        ]
        target = find_merge(r, primaries, state.config.merge_min_iou, earlier_only=False)
        if target is None:
            if r.placed:
                new.append(r)
            continue
        vp = _viewpoint_in(state.plans, rois[target])
        if vp is not None and vp.feasible:
            merged[r.id] = target  # already imaged (or about to be): not visited twice
        elif r.placed:
            # The earlier sighting could not be imaged (e.g. too far, too large): this
            # one takes over and the earlier becomes part of it.
            for later, prim in list(merged.items()):
                if prim == target:
                    merged[later] = r.id
            merged[target] = r.id
            new.append(r)
    return rois, merged, new


def _on_analysed(state: MissionState, event: Analysed) -> Transition:
    """Record the fit and the placed ROIs, merge them with earlier sightings, and plan the
    new ones (an empty plan when there are none)."""
    k = event.waypoint
    rois, merged, new = _merge_sightings(state, k, event.rois)
    fit_warnings = () if event.fit.warning is None else (f"W{k:02d}: {event.fit.warning}",)
    state = _done(
        state,
        f"analyse:W{k:02d}",
        fits={**state.fits, k: event.fit},
        rois=rois,
        merged_into=merged,
        warnings=(*state.warnings, *fit_warnings),
    )
    if not new:
        return _replace(state, plans={**state.plans, k: PlanRecord(k, (), ())}), []
    action = _plan_action(state, k)
    return _replace(state, in_flight=(*state.in_flight, action.key)), [action]


def _on_planned(state: MissionState, event: Planned) -> Transition:
    k = event.plan.waypoint
    return _done(state, f"plan:W{k:02d}", plans={**state.plans, k: event.plan}), []


def _on_stop_visited(state: MissionState, event: StopVisited) -> Transition:
    c = event.capture
    return _done(state, stop_key(c.stop_id), captures={**state.captures, c.stop_id: c}), []


def _on_assessment(state: MissionState, event: AssessmentReady) -> Transition:
    """Keep a good assessment (or the fallback's, whatever it says); a failure is a warning
    and the scheduler asks the fallback."""
    a = event.assessment
    final = dict(state.assessments)
    warnings = state.warnings
    if a.ok or a.role == "fallback":
        final[a.roi_id] = a
    if not a.ok:
        warnings = (
            *warnings,
            f"{a.roi_id}: {a.role} assessor {a.backend} failed "
            f"({a.failure_kind}): {a.failure_message}",
        )
    return _done(
        state,
        assessment_key(a.roi_id, a.role),
        assessment_attempts={
            **state.assessment_attempts,
            a.roi_id: (*state.assessment_attempts.get(a.roi_id, ()), a),
        },
        assessments=final,
        warnings=warnings,
    ), []


def _on_registered(state: MissionState, event: Registered) -> Transition:
    reg = event.registration
    rois, stops = revisit.place_known(state, reg.waypoint, reg)
    warnings = state.warnings + ((f"W{reg.waypoint:02d}: {reg.warning}",) if reg.warning else ())
    return _done(
        state,
        f"register:W{reg.waypoint:02d}",
        registrations={**state.registrations, reg.waypoint: reg},
        rois=rois,
        known_stops=stops,
        warnings=warnings,
    ), []


def _on_known_checked(state: MissionState, event: KnownChecked) -> Transition:
    c = event.check
    checks = {**state.known_checks, c.roi_id: (*state.known_checks.get(c.roi_id, ()), c)}
    return _done(state, f"check:{c.stop_id}", known_checks=checks), []


#: Events that change the mission's life cycle: handled in every phase.
_LIFE_CYCLE: dict[type, Callable[[MissionState, Any], Transition]] = {
    Start: _on_start,
    Resumed: _on_resumed,
    HardwareFaulted: _on_fault,
    FindingsWritten: _on_findings_written,
    BatteryLow: _on_battery_low,
    ReturnedToPortal: _on_returned,
}
#: Events of the work: handled while running (answers also once interrupted, see _apply).
_WORK: dict[type, Callable[[MissionState, Any], Transition]] = {
    FrameCaptured: _on_frame,
    ProposalReady: _on_proposal,
    Analysed: _on_analysed,
    Planned: _on_planned,
    StopVisited: _on_stop_visited,
    AssessmentReady: _on_assessment,
    LeftCulvert: _on_left_culvert,
    Registered: _on_registered,
    KnownChecked: _on_known_checked,
}


def _apply(state: MissionState, event: Event) -> Transition:
    """Fold one event into the state; may return actions that must follow it directly."""
    life_cycle = _LIFE_CYCLE.get(type(event))
    if life_cycle is not None:
        return life_cycle(state, event)
    work = _WORK.get(type(event))
    if work is None:
        raise TypeError(f"unknown event {type(event).__name__}")
    answer = isinstance(event, ProposalReady | AssessmentReady)
    if state.phase not in ("running", "finishing", "returning", "returned") and not (
        state.phase == "interrupted" and answer
    ):
        # Robot events after a fault change nothing. VLM answers that were in flight are
        # kept (the runner drains them before it writes the interrupted findings), so a
        # resumed mission does not ask again.
        return state, []
    return work(state, event)


def step(state: MissionState, event: Event) -> Transition:
    """The transition: fold ``event`` into ``state`` and decide what to start next."""
    state, direct = _apply(state, event)
    state, scheduled = _schedule(state)
    return state, direct + scheduled


def replay_events(config: MissionConfig, events: Sequence[Event]) -> MissionState:
    """Rebuild the state from journaled events (the actions they caused are not repeated)."""
    state = initial_state(config)
    for ev in events:
        state, _ = step(state, ev)
    return state
