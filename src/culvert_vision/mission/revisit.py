"""Revisit inspections, the pure part: the known defects of an earlier inspection, the
registration of this run's odometry against the earlier one, where each known defect's
close-up is taken in the corrected frame, and the revisit's agenda.

Frames. ``E`` is the earlier run's odometry frame (its findings, close-up viewpoints and
camera-1 frames are in it); ``N`` is this run's. They differ by a start offset and a scale
error: ``x_N = (x_E - offset_m) * (1 + scale_error)`` (:class:`RegistrationRecord`), the same
convention as the simulator's ``robot: {odometry_offset_m, odometry_scale_error}``.

Registration. At every waypoint camera-1's frame is unrolled onto the fitted culvert wall
(x along the barrel, angle around it) and high-passed along x (the flood light's fall-off is
fixed to the robot, the wall's texture, joints and defects to the culvert); the axial shift
that best correlates it with the earlier frame of the same waypoint is one observation of
``x_E - x_N`` there (:func:`register_frames`). A line through the observations so far
(weighted, outliers dropped) gives the offset, and the scale once they span enough of the
culvert (:func:`fit_registration`). The first is there before the first known defect is due.

The agenda (:func:`revisit_agenda`): at each waypoint the frame, its registration, the known
defects' close-ups of that stretch in ascending x (each followed by a check against the
earlier close-up; one not found where expected is looked for around it, ``SEARCH_OFFSETS_M``),
then the new ROIs of the previous waypoint (``RevisitPlan.new_stop_lag``), whose proposal
had the robot's walk to answer.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle, ray_exit_param, wall_angle
from culvert_vision.geometry.wallpatch import WallPatch, patch_overlap
from culvert_vision.mission.records import (
    Extent,
    Hypothesis,
    Point3,
    RoiRecord,
    StopRecord,
    ViewpointRecord,
)

if TYPE_CHECKING:
    from culvert_vision.mission.controller import AgendaItem, MissionState

F64 = NDArray[np.float64]

#: Where a known defect not found at its expected stop is looked for next (m along x).
SEARCH_OFFSETS_M: tuple[float, ...] = (0.3, -0.3, 0.6, -0.6)
#: Unrolled grid of a camera-1 frame: wall from 1 to 5.5 m ahead, 2 cm bins, 10 deg sectors.
GRID_AHEAD_M: tuple[float, float] = (1.0, 5.5)
GRID_BIN_M = 0.02
GRID_SECTORS = 72
MAX_SHIFT_M = 1.2  # the largest odometry offset the registration looks for
MIN_SCALE_SPAN_M = 15.0  # observations spanning less fit the offset only
KNOWN_PREFIX = "K-"
#: The share of a revisit's waypoints whose plan has new stops (the paced agenda's prior: a
#: wait longer than this share of a walk back one stretch and on again defers the plan).
DEFER_NEW_STOP_SHARE = 0.25
#: At most this many waypoints past the lag a plan's new stops may be deferred.
DEFER_MAX_EXTRA_LAG = 1


# -- records ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class KnownDefect:
    """A defect of the earlier inspection, in its frame E: the finding's patch, kind, the
    close-up viewpoint that framed it best, and its last measurements (units in the keys)."""

    previous_finding: str
    kind: str | None
    label: str | None
    rationale: str
    extent: Extent
    center_S: Point3
    clock_h: float | None
    pan_rad: float
    tilt_rad: float
    x_m: float  # the close-up's base position (E)
    closeup: str | None  # path of the earlier close-up, relative to the earlier run folder
    measurement: dict[str, float | None]
    condition_state: int | None = None
    box: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)  # in the earlier frame
    track: str | None = None  # the archive's track key, when revisited from the archive

    @property
    def roi_id(self) -> str:
        return KNOWN_PREFIX + self.previous_finding


@dataclass(frozen=True)
class ReferenceFrame:
    """An earlier camera-1 frame (paths relative to the earlier run folder)."""

    waypoint: int
    x_m: float
    path: str
    width: int
    height: int
    T_S_C1: tuple[tuple[float, ...], ...]
    radius_m: float
    center_y_m: float
    center_z_m: float


@dataclass(frozen=True)
class Pace:
    """How long the robot's work takes, for the agenda's forecast: walking at ``speed_m_s``,
    a close-up stop ``stop_s`` (settle, capture, the gait's stop and start)."""

    speed_m_s: float
    stop_s: float

    def __post_init__(self) -> None:
        if not (self.speed_m_s > 0 and self.stop_s >= 0):
            raise ValueError(
                f"pace needs speed_m_s > 0 and stop_s >= 0, got {self.speed_m_s}, {self.stop_s}"
            )


@dataclass(frozen=True)
class RevisitPlan:
    """What a revisit flies against: the earlier inspection and its known defects."""

    source: str  # the earlier run folder (absolute), or "archive:<url>#<inspection>"
    source_mission: str
    source_date: str
    culvert: str | None
    known: tuple[KnownDefect, ...]
    frames: tuple[ReferenceFrame, ...] = ()
    search: bool = True
    label: str = ""  # where it came from, for people ("archive inspection 3 of culvert-110")
    #: New ROIs of waypoint k are visited after waypoint k + lag's known close-ups: more lag
    #: hides more of the proposer's latency, at the cost of a longer walk back to new ones.
    new_stop_lag: int = 1
    #: The robot's pace: with it, each waypoint's new stops join the agenda where its plan is
    #: forecast to be in (at the latest ``new_stop_lag`` waypoints on), in x order with the
    #: known stops still ahead (:func:`paced_agenda`); None: after waypoint k + lag's known
    #: stops, as revisits before it were flown.
    pace: Pace | None = None


@dataclass(frozen=True)
class ShiftObservation:
    """One registration observation: at this run's ``x_m`` (N), ``x_E - x_N = shift_m``."""

    waypoint: int
    x_m: float
    shift_m: float
    unc_m: float
    score: float  # peak correlation
    prominence: float = 0.0  # the peak above the other shifts' correlations, in their std


@dataclass(frozen=True)
class RegistrationRecord:
    """This run's odometry against the earlier run's after waypoint ``waypoint``:
    ``x_N = (x_E - offset_m) * (1 + scale_error)``, with 1-sigma uncertainties."""

    waypoint: int
    offset_m: float
    offset_unc_m: float | None  # None: not registered
    scale_error: float
    scale_unc: float | None  # None: the scale was not fitted (too short a stretch)
    observations: tuple[ShiftObservation, ...]
    used: int
    method: str
    warning: str | None = None

    def to_this(self, x_E: float) -> float:
        """An earlier-run x (E) in this run's odometry (N)."""
        return (x_E - self.offset_m) * (1.0 + self.scale_error)

    def to_earlier(self, x_N: float) -> float:
        return x_N / (1.0 + self.scale_error) + self.offset_m


@dataclass(frozen=True)
class KnownCheck:
    """A known defect's close-up against the earlier one: ``found`` when the wall around it
    aligns (``shift_px`` of the new image against the old, correlation ``score``)."""

    roi_id: str
    stop_id: str
    found: bool
    shift_px: tuple[float, float]
    score: float
    note: str = ""


IDENTITY = RegistrationRecord(-1, 0.0, None, 0.0, None, (), 0, "none")


# -- registration (pure numpy) ---------------------------------------------------------------


def unrolled_wall(
    rgb: NDArray[Any],
    camera: PinholeCamera,
    T_S_C1: F64,
    circle: CulvertCircle,
    x_range_m: tuple[float, float],
) -> F64:
    """The frame's wall as a grid (n_x, GRID_SECTORS) of high-passed log brightness along x
    (NaN where unseen), x bins of GRID_BIN_M from ``x_range_m[0]``; rgb (H, W, 3) uint8."""
    h, w = rgb.shape[:2]
    if (w, h) != (camera.width, camera.height):
        raise ValueError(
            f"rgb shape {rgb.shape} does not match the camera {camera.width}x{camera.height}"
        )
    step = max(1, round(w / 640))
    us, vs = np.meshgrid(np.arange(0, w, step) + 0.5, np.arange(0, h, step) + 0.5)
    uv = np.stack([us.ravel(), vs.ravel()], axis=1)
    T = np.asarray(T_S_C1, dtype=np.float64)
    d_S = camera.rays(uv) @ T[:3, :3].T
    t = ray_exit_param(T[:3, 3], d_S, circle)
    ok = np.isfinite(t) & (t > 0)
    p = T[:3, 3] + np.where(ok, t, 0.0)[:, None] * d_S
    ang = wall_angle(p, circle)
    x = p[:, 0]
    grey = rgb[::step, ::step].reshape(-1, 3).astype(np.float64).mean(axis=1)
    # Walls only: the invert (under standing water, rippling) and the dark holes are out.
    ok &= (np.abs(ang - math.pi) > math.radians(55)) & (grey > 2.0)
    ok &= (x >= x_range_m[0]) & (x < x_range_m[1])
    nx = math.ceil((x_range_m[1] - x_range_m[0]) / GRID_BIN_M)
    ix = np.clip(((x - x_range_m[0]) / GRID_BIN_M).astype(int), 0, nx - 1)
    ia = np.clip((ang / (2 * math.pi) * GRID_SECTORS).astype(int), 0, GRID_SECTORS - 1)
    flat = (ix * GRID_SECTORS + ia)[ok]
    val = np.log(grey[ok] + 1.0)
    s = np.bincount(flat, val, nx * GRID_SECTORS).reshape(nx, GRID_SECTORS)
    n = np.bincount(flat, None, nx * GRID_SECTORS).reshape(nx, GRID_SECTORS)
    grid = np.where(n > 0, s / np.maximum(n, 1), np.nan)
    return _high_pass(grid, round(0.3 / GRID_BIN_M))


def _high_pass(grid: F64, half: int) -> F64:
    """Each sector minus its moving mean over 2 * half + 1 bins along x (NaN-aware)."""
    valid = np.isfinite(grid)
    g = np.where(valid, grid, 0.0)
    k = np.ones(2 * half + 1)
    out = np.full_like(grid, np.nan)
    for j in range(grid.shape[1]):
        s = np.convolve(g[:, j], k, "same")
        c = np.convolve(valid[:, j].astype(float), k, "same")
        m = c > half
        out[m & valid[:, j], j] = (g[:, j] - s / np.maximum(c, 1))[m & valid[:, j]]
    return out


def match_shift(
    ref: F64, cur: F64, max_shift_m: float = MAX_SHIFT_M
) -> tuple[float, float, float, float]:
    """The shift (m) of ``cur`` against ``ref`` (both (n_x, sectors), same x origin) that
    correlates best: ``x_ref = x_cur + shift``. Returns (shift_m, unc_m, peak correlation,
    prominence: how many standard deviations of the other shifts' correlations the peak
    stands above their median)."""
    if ref.shape != cur.shape:
        raise ValueError(f"grids must have one shape, got {ref.shape} and {cur.shape}")
    n = ref.shape[0]
    S = min(int(max_shift_m / GRID_BIN_M), n // 2)
    shifts = np.arange(-S, S + 1)
    score = np.full(len(shifts), -1.0)
    for i, s in enumerate(shifts):
        a = ref[max(0, s) : n + min(0, s)]
        b = cur[max(0, -s) : n - max(0, s)]
        m = np.isfinite(a) & np.isfinite(b)
        if m.sum() < 200:
            continue
        av, bv = a[m] - a[m].mean(), b[m] - b[m].mean()
        den = math.sqrt(float((av * av).sum() * (bv * bv).sum()))
        score[i] = float((av * bv).sum() / den) if den > 0 else -1.0
    i = int(np.argmax(score))
    peak = float(score[i])
    frac = 0.0
    if 0 < i < len(shifts) - 1 and score[i - 1] > -1 and score[i + 1] > -1:
        y0, y1, y2 = score[i - 1], peak, score[i + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    # Uncertainty: the width of the peak (where the correlation stays within 0.05 of it),
    # widened when a far peak nearly as high makes the match ambiguous.
    near = np.abs(shifts - shifts[i]) > 4
    second = float(score[near].max()) if near.any() else -1.0
    width = float(np.sum(score >= peak - 0.05)) * GRID_BIN_M / 2
    unc = max(GRID_BIN_M / 2, width / 2)
    if second > peak - 0.02:
        unc = max(
            unc, 0.5 * float(np.abs(shifts[near][np.argmax(score[near])] - shifts[i])) * GRID_BIN_M
        )
    rest = score[near & (score > -1)]
    prom = (peak - float(np.median(rest))) / max(float(rest.std()), 1e-6) if len(rest) > 5 else 0.0
    return (float(shifts[i]) + frac) * GRID_BIN_M, unc, peak, prom


def register_frames(
    waypoint: int,
    x_m: float,
    ref: tuple[NDArray[Any], PinholeCamera, F64, CulvertCircle],
    cur: tuple[NDArray[Any], PinholeCamera, F64, CulvertCircle],
    length_m: float = math.inf,
) -> ShiftObservation:
    """One observation of ``x_E - x_N`` from the earlier and this run's frames of a waypoint
    (each: rgb (H, W, 3), camera, T_S_C1 (4, 4) in its own run's frame, culvert circle)."""
    lo, hi = x_m + GRID_AHEAD_M[0], min(x_m + GRID_AHEAD_M[1], length_m)  # not past the end
    if hi - lo < 2.0:
        return ShiftObservation(waypoint, x_m, 0.0, 1.0, 0.0, 0.0)  # nothing to compare
    g_ref = unrolled_wall(ref[0], ref[1], ref[2], ref[3], (lo, hi))
    g_cur = unrolled_wall(cur[0], cur[1], cur[2], cur[3], (lo, hi))
    shift, unc, score, prom = match_shift(g_ref, g_cur)
    return ShiftObservation(waypoint, 0.5 * (lo + hi), shift, unc, score, prom)


def fit_registration(
    waypoint: int, observations: Sequence[ShiftObservation], min_prominence: float = 3.0
) -> RegistrationRecord:
    """The offset (and scale, over a long enough stretch) from the observations so far:
    weighted least squares of ``shift = a + b x_N``, dropping weak matches and outliers."""
    # A weak peak can be right: the line's outlier test, not this threshold, is the guard.
    obs = [o for o in observations if o.prominence >= min_prominence and math.isfinite(o.shift_m)]
    if not obs:
        return RegistrationRecord(
            waypoint, 0.0, None, 0.0, None, tuple(observations), 0, "none",
            "no camera-1 frame matched the earlier run's: known defects are placed unregistered",
        )  # fmt: skip
    x = np.array([o.x_m for o in obs])
    y = np.array([o.shift_m for o in obs])
    w = 1.0 / np.array([max(o.unc_m, 0.01) for o in obs]) ** 2
    keep = np.ones(len(obs), bool)
    for _ in range(3):
        a, b, cov, method = _line(x[keep], y[keep], w[keep])
        res = np.abs(y - (a + b * x))
        new_keep = res <= np.maximum(0.1, 3.0 / np.sqrt(w))
        if new_keep.sum() < max(1, keep.sum() // 2) or (new_keep == keep).all():
            break
        keep = new_keep
    a, b, cov, method = _line(x[keep], y[keep], w[keep])
    # shift = x_E - x_N = offset + x_N (1 / (1 + s) - 1): b = 1 / (1 + s) - 1.
    s = 1.0 / (1.0 + b) - 1.0
    return RegistrationRecord(
        waypoint,
        float(a),
        float(math.sqrt(max(cov[0][0], 0.0))),
        float(s),
        float(math.sqrt(max(cov[1][1], 0.0))) if method == "offset+scale" else None,
        tuple(observations),
        int(keep.sum()),
        method,
    )


def _line(x: F64, y: F64, w: F64) -> tuple[float, float, list[list[float]], str]:
    """Weighted fit of y = a + b x (b = 0 when x spans too little); (a, b, cov, method)."""
    if len(x) < 3 or float(x.max() - x.min()) < MIN_SCALE_SPAN_M:
        a = float(np.sum(w * y) / np.sum(w))
        # The scatter of the observations, or their own uncertainty, whichever is larger.
        var = 1.0 / float(np.sum(w))
        if len(x) > 1:
            var = max(var, float(np.sum(w * (y - a) ** 2) / np.sum(w)) / (len(x) - 1))
        return a, 0.0, [[var, 0.0], [0.0, math.inf]], "offset"
    A = np.stack([np.ones_like(x), x], axis=1)
    Aw = A * w[:, None]
    N = A.T @ Aw
    coef = np.linalg.solve(N, Aw.T @ y)
    res = y - A @ coef
    dof = max(1, len(x) - 2)
    s2 = max(1.0, float(np.sum(w * res**2)) / dof)
    cov = (np.linalg.inv(N) * s2).tolist()
    return float(coef[0]), float(coef[1]), cov, "offset+scale"


# -- known defects in this run's frame -------------------------------------------------------


def current_registration(state: MissionState, k: int) -> RegistrationRecord:
    """The latest registration at or before waypoint k (identity before the first)."""
    done = [j for j in state.registrations if j <= k]
    return state.registrations[max(done)] if done else IDENTITY


def _segment(state: MissionState, x_N: float) -> int:
    cfg = state.config
    k = 0
    for j in range(state.n_waypoints):
        if cfg.capture_x(j) <= x_N + 1e-9:
            k = j
    return k


def known_roi(kd: KnownDefect, reg: RegistrationRecord, waypoint: int) -> RoiRecord:
    """The known defect placed in this run's frame as an ROI of ``waypoint``."""
    e = kd.extent
    ext = Extent(reg.to_this(e.x_min_m), reg.to_this(e.x_max_m), e.angle_start_rad, e.angle_end_rad)
    c = kd.center_S
    hyp = Hypothesis(
        box=kd.box,
        rationale=f"known defect {kd.previous_finding} (revisit): {kd.rationale}",
        follow_up_probability=1.0,
        confidence=None,
        label=kd.label,
    )
    return RoiRecord(
        kd.roi_id,
        waypoint,
        1000 + len(kd.previous_finding),
        hyp,
        ((reg.to_this(c[0]), c[1], c[2]),),
        (reg.to_this(c[0]), c[1], c[2]),
        ext,
        (ext.x_max_m - ext.x_min_m, 0.0),
        kd.clock_h,
        None,
    )


def place_known(
    state: MissionState, k: int, reg: RegistrationRecord
) -> tuple[dict[str, RoiRecord], dict[str, StopRecord]]:
    """The ROIs and base stops of the known defects after waypoint k's registration: those
    not yet imaged, in the stretch of waypoint k or later, move to the corrected frame."""
    plan = state.config.revisit
    rois, stops = dict(state.rois), dict(state.known_stops)
    if plan is None:
        return rois, stops
    for kd in plan.known:
        sid = kd.roi_id + "-S"
        old = stops.get(kd.roi_id)
        if sid in state.captures or (old is not None and old.waypoint < k):
            continue
        x = reg.to_this(kd.x_m)
        seg = max(k, _segment(state, x))
        rois[kd.roi_id] = known_roi(kd, reg, seg)
        stops[kd.roi_id] = StopRecord(sid, seg, float(x), kd.pan_rad, kd.tilt_rad, (kd.roi_id,))
    return rois, stops


def known_stops_for(state: MissionState, rid: str) -> list[StopRecord]:
    """A known defect's stops: the expected one, then one per search after a miss."""
    base = state.known_stops.get(rid)
    if base is None:
        return []
    stops = [base]
    checks = state.known_checks.get(rid, ())
    for i, c in enumerate(checks):
        if (
            c.found
            or i >= len(SEARCH_OFFSETS_M)
            or not (state.config.revisit and state.config.revisit.search)
        ):
            break
        x = base.x_m + SEARCH_OFFSETS_M[i]
        stops.append(
            StopRecord(f"{base.id}{i + 1}", base.waypoint, x, base.pan_rad, base.tilt_rad, (rid,))
        )
    return stops


def known_viewpoint(state: MissionState, rid: str) -> ViewpointRecord | None:
    s = state.known_stops.get(rid)
    if s is None:
        return None
    return ViewpointRecord(rid, True, None, s.pan_rad, s.tilt_rad, s.x_m, 0.0, {})


def match_known(new: RoiRecord, known: Iterable[RoiRecord], min_iou: float) -> str | None:
    """The known defect a proposal sees (patches overlapping, looser than between two of
    this run's sightings: the known patch is the earlier close-up's, the proposal's is seen
    from metres away), or None."""
    if new.extent is None:
        return None
    best_id, best = None, 0.0
    pa = WallPatch.of_extent(new.extent)
    for r in known:
        if r.extent is None:
            continue
        iou, inside = patch_overlap(pa, WallPatch.of_extent(r.extent))
        score = max(iou, 0.8 * inside) if (iou >= 0.5 * min_iou or inside >= 0.4) else 0.0
        if _same_joint(new, r):  # a joint rings the barrel: another arc of it is the same
            score = max(score, 0.5)
        if score > best:
            best_id, best = r.id, score
    return best_id


def _same_joint(a: RoiRecord, b: RoiRecord, tol_m: float = 0.15) -> bool:
    if a.extent is None or b.extent is None:
        return False
    if (
        "joint" not in a.hypothesis.rationale.lower()
        or "joint" not in b.hypothesis.rationale.lower()
    ):
        return False
    return (
        a.extent.x_min_m - tol_m <= b.extent.x_max_m
        and b.extent.x_min_m - tol_m <= a.extent.x_max_m
    )


# -- the agenda ------------------------------------------------------------------------------


def revisit_agenda(state: MissionState) -> list[AgendaItem]:
    """Frames, registrations, known stops of each stretch (with their checks and searches),
    and the previous waypoint's new stops; a pure function of the journaled records."""
    plan = state.config.revisit
    if plan is not None and plan.pace is not None:
        return paced_agenda(state, plan.pace)
    n = state.n_waypoints
    items: list[AgendaItem] = []
    lag = state.config.revisit.new_stop_lag if state.config.revisit else 1
    by_seg: dict[int, list[StopRecord]] = {}
    for s in state.known_stops.values():
        by_seg.setdefault(s.waypoint, []).append(s)
    for k in range(n):
        items.append(("frame", k))
        if k not in state.registrations:
            items.append(("wait", ("register", k)))
            return items
        for base in sorted(by_seg.get(k, []), key=lambda s: (s.x_m, s.id)):
            rid = base.roi_ids[0]
            for s in known_stops_for(state, rid):
                items.append(("stop", s))
                if s.id not in state.captures:
                    return items
                if not _checked(state, rid, s.id):
                    items.append(("wait", ("check", rid)))
                    return items
        if k >= lag and not _new_stops(state, k - lag, items):
            return items
    for j in range(max(0, n - lag), n):
        if not _new_stops(state, j, items):
            return items
    return items


class _Forecast:
    """Where the robot is and when, as the agenda is laid out: walking at the pace's speed,
    each close-up stop its stop time, and standing while it waits for a plan (the forecast
    latency after its frame). Predicted from the plans alone, never from when an answer
    came, so the agenda is a pure function of the journaled records."""

    def __init__(self, pace: Pace) -> None:
        self.pace = pace
        self.t = 0.0
        self.x = 0.0

    def walk_s(self, x_m: float) -> float:
        return abs(x_m - self.x) / self.pace.speed_m_s

    def go(self, x_m: float, stop: bool) -> None:
        self.t += self.walk_s(x_m) + (self.pace.stop_s if stop else 0.0)
        self.x = x_m


class _Paced:
    """The paced agenda being laid out (:func:`paced_agenda`): the items so far, the
    forecast, the waypoints whose new stops are still to join, and the new stops that have
    joined and lie ahead of the robot (ascending x)."""

    def __init__(self, state: MissionState, pace: Pace) -> None:
        self.state = state
        self.items: list[AgendaItem] = []
        self.fc = _Forecast(pace)
        self.latency_s = state.config.expected_latency_s
        self.arrival: dict[int, float] = {}
        self.pending: list[int] = []
        self.ahead: list[StopRecord] = []
        assert state.config.revisit is not None
        self.lag = state.config.revisit.new_stop_lag
        # a walk back one stretch and on again, as likely as a waypoint with new stops
        spacing = state.config.waypoint_spacing_m
        self.defer_s = DEFER_NEW_STOP_SHARE * 2.0 * spacing / pace.speed_m_s

    def frame(self, k: int) -> None:
        x = self.state.config.capture_x(k)
        self.items.append(("frame", k))
        self.fc.go(x, stop=False)
        self.arrival[k] = self.fc.t + self.latency_s
        self.pending.append(k)

    def stop(self, s: StopRecord) -> None:
        self.items.append(("stop", s))
        self.fc.go(s.x_m, stop=True)

    def ahead_until(self, x_m: float) -> None:
        """The joined new stops that lie before ``x_m``, in ascending x."""
        while self.ahead and self.ahead[0].x_m < x_m:
            self.stop(self.ahead.pop(0))

    def join_due(self, next_x_m: float | None, end_of: int | None = None) -> bool:
        """Join the new stops of the plans that are due before the robot walks on to
        ``next_x_m``: those forecast to be in before it is half way there and, at the end of
        stretch ``end_of``, those whose lag is up there. False (a wait appended) while a
        due plan is missing."""
        while self.pending:
            k = self.pending[0]
            half = 0.5 * self.fc.walk_s(next_x_m) if next_x_m is not None else 0.0
            if self.fc.t + half < self.arrival[k] and not self._forced(k, end_of):
                return True
            plan = self.state.plans.get(k)
            if plan is None:
                self.items.append(("wait", k))
                return False
            self.pending.pop(0)
            self.fc.t = max(self.fc.t, self.arrival[k])
            new = sorted(plan.stops, key=lambda s: (s.x_m, s.id))
            x0 = self.fc.x
            for s in [s for s in new if s.x_m < x0]:  # behind: back to the lowest, then up
                self.stop(s)
            self.ahead = sorted(
                self.ahead + [s for s in new if s.x_m >= x0], key=lambda s: (s.x_m, s.id)
            )
        return True

    def _forced(self, k: int, end_of: int | None) -> bool:
        """Whether waypoint k's plan must join at the end of stretch ``end_of``: its lag is
        up, unless the robot would stand waiting there longer than a walk back for its new
        stops is likely to cost one stretch later (then it joins there, or at the end)."""
        if end_of is None:
            return False
        n = self.state.n_waypoints
        if end_of >= n:
            return True
        lag = end_of - k
        if lag < self.lag:
            return False
        idle = self.arrival[k] - self.fc.t
        return lag >= self.lag + DEFER_MAX_EXTRA_LAG or end_of + 1 >= n or idle <= self.defer_s


def paced_agenda(state: MissionState, pace: Pace) -> list[AgendaItem]:
    """The revisit's agenda with a forecast of the robot's time: frames and known stops in
    ascending x as in :func:`revisit_agenda`, and each waypoint's new stops joining where
    its plan is forecast to be in (a wait there when it is not), at the latest after waypoint
    k + lag's known stops, then visited in x order with the known stops still ahead. The
    robot waits only where its plan is due, and it does not walk back over known stops to
    reach a new one."""
    cfg = state.config
    lay = _Paced(state, pace)
    by_seg: dict[int, list[StopRecord]] = {}
    for s in state.known_stops.values():
        by_seg.setdefault(s.waypoint, []).append(s)
    for k in range(state.n_waypoints):
        x = cfg.capture_x(k)
        if not lay.join_due(x):
            return lay.items
        lay.ahead_until(x)
        lay.frame(k)
        if k not in state.registrations:
            lay.items.append(("wait", ("register", k)))
            return lay.items
        for base in sorted(by_seg.get(k, []), key=lambda s: (s.x_m, s.id)):
            rid = base.roi_ids[0]
            for s in known_stops_for(state, rid):
                if not lay.join_due(s.x_m):
                    return lay.items
                lay.ahead_until(s.x_m)
                lay.stop(s)
                if s.id not in state.captures:
                    return lay.items
                if not _checked(state, rid, s.id):
                    lay.items.append(("wait", ("check", rid)))
                    return lay.items
        if not lay.join_due(None, end_of=k):
            return lay.items
    if lay.join_due(None, end_of=state.n_waypoints):
        lay.ahead_until(math.inf)
    return lay.items


def _checked(state: MissionState, rid: str, stop_id: str) -> bool:
    return any(c.stop_id == stop_id for c in state.known_checks.get(rid, ()))


def _new_stops(state: MissionState, k: int, items: list[AgendaItem]) -> bool:
    """Append waypoint k's planned stops (False, with a wait, while its plan is missing)."""
    plan = state.plans.get(k)
    if plan is None:
        items.append(("wait", k))
        return False
    items += [("stop", s) for s in sorted(plan.stops, key=lambda s: (s.x_m, s.id))]
    return True


def proposal_reserve(state: MissionState) -> int:
    """VLM slots assessments leave free (1 in a revisit while frames remain): a revisit's
    known close-ups come fast, and their assessments must not hold up the next frame's
    proposal, which the robot's schedule waits on."""
    cfg = state.config
    if cfg.revisit is None or cfg.effective_max_in_flight < 2:
        return 0
    return 1 if len(state.frames) < state.n_waypoints or _proposals_pending(state) else 0


def _proposals_pending(state: MissionState) -> bool:
    return any(k not in state.proposals for k in state.frames)


def pending_checks(state: MissionState, only: str | None = None) -> list[tuple[str, str]]:
    """(roi id, stop id) of known close-ups taken and not yet checked (of ROI ``only``)."""
    out = []
    for rid in sorted(state.known_stops) if only is None else [only]:
        for s in known_stops_for(state, rid):
            if s.id in state.captures and not _checked(state, rid, s.id):
                out.append((rid, s.id))
    return out
