"""Repeat inspections: defects tracked across runs of the same culvert (the paper's future work
"repeat inspections that track defects over time").

Pure core (no file I/O; :mod:`~culvert_vision.report.history_io` reads run folders). Given runs
in time order, each a list of findings, the culvert circle and the images the run took:

1. **Odometry offset.** Each run's x starts at its own mission start, so the same defect sits at
   a slightly different x in every run. The offset of run k against the first run (x_k = x_0 +
   offset) is estimated robustly: a coarse vote over candidate shifts (the x differences of
   wall patches that overlap around the wall, within ``max_offset_m``) picks the shift that
   matches the most tracks one-to-one, then the offset is refined to the median of the centre
   x differences of the confident pairs (IoU >= ``confident_iou``), re-matched until it
   settles. Fewer than ``min_offset_pairs`` agreeing pairs: offset 0, said in a note. A
   robust slope of the differences along x (an odometry scale error) is measured and noted
   when it moves the offset by more than ``max_drift_m`` over the culvert.
2. **Matching.** The report's rule (:func:`~culvert_vision.report.evaluation.match_matrix`:
   IoU >= 0.1 on the unrolled wall, wrap-aware at the crown, or a centre inside), applied both
   ways, after removing the offset. One finding per track by maximum IoU (Hungarian); a second
   finding on an already tracked patch (a re-sighting the mission did not merge) is attached to
   that track, not counted as new.
3. **Status per run.** ``baseline`` (first run), ``new``, ``persisting``, ``grown`` /
   ``shrunk`` (area on the wall, or its extent along or around, up / down by more than
   ``growth_ratio`` against the last run that saw it, and not by a trifle), ``reappeared``
   (seen again after a run that did not see it), ``resolved`` (not found although an image of
   this run covered at least ``coverage_min`` of its patch: a close-up, or a camera-1 frame a
   proposer answered on, within ``frame_max_range_m``), ``not_revisited`` (not found, and no
   image of this run covered it). Label changes (e.g. Not Confirmed -> Confirmed) are listed
   per track.

Positions of tracks are in the first run's x (``x_ref_m``); per-run entries also keep the run's
own x.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from culvert_vision.errors import UserError
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.wallpatch import WallPatch, arc_overlap, patch_iou
from culvert_vision.report.evaluation import (
    IOU_MIN,
    _centre,
    finding_patch,
    match_matrix,
    patch_in_view,
    patch_in_views,
)
from culvert_vision.report.findings import Finding
from culvert_vision.runfolder.findings import POSITIVE_LABELS

HISTORY_SCHEMA = "culvert-vision/history/1"
Status = Literal[
    "baseline",
    "new",
    "persisting",
    "grown",
    "shrunk",
    "reappeared",
    "resolved",
    "not_revisited",
]
STATUSES: tuple[str, ...] = get_args(Status)
SEEN_STATUSES = frozenset({"baseline", "new", "persisting", "grown", "shrunk", "reappeared"})


class HistoryError(UserError, ValueError):
    """The runs cannot be compared (fewer than two, different culverts); says what to do."""


@dataclass(frozen=True)
class HistoryConfig:
    """Tolerances of the tracking (see the module docstring)."""

    max_offset_m: float = 2.0
    offset_step_m: float = 0.05
    offset_candidates: int = 8
    max_drift_m: float = 0.1
    confident_iou: float = 0.3
    min_offset_pairs: int = 2
    iou_min: float = IOU_MIN
    growth_ratio: float = 2.0
    min_area_change_m2: float = 0.01
    coverage_min: float = 0.5
    frame_max_range_m: float = 6.0
    closeup_max_range_m: float = 4.0
    #: False: take every run's x as it is (runs already referenced to the portal, e.g. by a
    #: survey), no offset estimated.
    estimate_offsets: bool = True

    def __post_init__(self) -> None:
        if self.growth_ratio <= 1.0:
            raise HistoryError(f"growth_ratio must exceed 1 (got {self.growth_ratio})")
        if not 0.0 < self.coverage_min <= 1.0:
            raise HistoryError(f"coverage_min must be in (0, 1] (got {self.coverage_min})")
        if self.max_offset_m < 0 or self.offset_step_m <= 0:
            raise HistoryError("max_offset_m must be >= 0 and offset_step_m > 0")


@dataclass(frozen=True)
class View:
    """One image a run took: camera pose ``T_S_C`` (4, 4) in the run's CCF and its model."""

    kind: Literal["frame", "closeup"]
    path: str
    T_S_C: NDArray[np.float64]
    camera: PinholeCamera

    def __post_init__(self) -> None:
        if np.shape(self.T_S_C) != (4, 4):
            raise ValueError(f"View {self.path}: T_S_C must be (4, 4), got {np.shape(self.T_S_C)}")


@dataclass
class RunRecord:
    """What the tracking needs of one run (built by history_io from a run folder)."""

    name: str
    findings: Sequence[Finding]
    circle: CulvertCircle
    views: Sequence[View] = ()
    started: datetime | None = None
    scene: str | None = None
    path: str | None = None
    notes: list[str] = field(default_factory=list)


# -- pure helpers --------------------------------------------------------------------------
def patch_area_m2(p: WallPatch, radius_m: float) -> float:
    """Area on the wall: along extent times arc length at the culvert radius."""
    return p.area * radius_m


def view_coverage(
    patch: WallPatch, circle: CulvertCircle, view: View, max_range_m: float, n: int = 9
) -> float:
    """Fraction of a wall patch's sample points (n*n grid) in front of the view's camera, inside
    its image and within ``max_range_m``. The culvert's inside is convex from the axis, so no
    wall point hides another."""
    return patch_in_view(patch, circle, view.camera, view.T_S_C, max_range_m, n)


def best_coverage(
    patch: WallPatch, circle: CulvertCircle, views: Sequence[View], config: HistoryConfig
) -> tuple[float, str | None]:
    """Best coverage of a patch by any view of a run, and that view's image path (the first
    such view in ``views``' order). Views of one camera and range are computed as one array
    (:func:`patch_in_views`): the same fractions as :func:`view_coverage` one by one."""
    cov = np.zeros(len(views))
    groups: dict[tuple[PinholeCamera, str], list[int]] = {}
    for i, v in enumerate(views):
        groups.setdefault((v.camera, v.kind), []).append(i)
    for (camera, kind), idx in groups.items():
        r = config.closeup_max_range_m if kind == "closeup" else config.frame_max_range_m
        Ts = np.stack([views[i].T_S_C for i in idx])
        cov[idx] = patch_in_views(patch, circle, camera, Ts, r)
    best, where = 0.0, None
    for v, c in zip(views, cov.tolist(), strict=True):
        if c > best:
            best, where = c, v.path
    return best, where


def _match_both_ways(
    a: Sequence[WallPatch],
    ca: Sequence[tuple[float, float]],
    b: Sequence[WallPatch],
    cb: Sequence[tuple[float, float]],
    iou_min: float,
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """(A, B) match flags and IoUs: the report's rule (match_matrix) with either centre inside
    the other. Only pairs whose x ranges touch are tested: both a positive IoU and a centre
    inside need that, so the result is the full rule's, in O(pairs that touch)."""
    out_m = np.zeros((len(a), len(b)), dtype=bool)
    out_iou = np.zeros((len(a), len(b)))
    if not a or not b:
        return out_m, out_iou
    lo_a = np.array([p.x_min for p in a])
    hi_a = np.array([p.x_max for p in a])
    lo_b = np.array([p.x_min for p in b])
    hi_b = np.array([p.x_max for p in b])
    eps = 1e-9
    touch = (lo_a[:, None] <= hi_b[None, :] + eps) & (lo_b[None, :] <= hi_a[:, None] + eps)
    for i, j in zip(*np.nonzero(touch), strict=True):
        m_ab, iou = match_matrix([a[i]], [ca[i]], [b[j]], iou_min)
        m_ba, _ = match_matrix([b[j]], [cb[j]], [a[i]], iou_min)
        out_m[i, j] = bool(m_ab[0, 0] or m_ba[0, 0])
        out_iou[i, j] = float(iou[0, 0])
    return out_m, out_iou


def assign(
    match: NDArray[np.bool_], iou: NDArray[np.float64]
) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """One-to-one pairs (track i, finding j) maximising IoU among matching pairs, and the extra
    matches (track i, finding j) of findings left over that match an assigned track."""
    T, F = match.shape
    if T == 0 or F == 0 or not match.any():
        return [], []
    # Matching pairs get a large reward so the count of pairs comes first, IoU second.
    score = np.where(match, 1.0 + iou, 0.0)
    rows, cols = linear_sum_assignment(-score)
    pairs = [(int(i), int(j)) for i, j in zip(rows, cols, strict=True) if match[i, j]]
    taken_f = {j for _, j in pairs}
    taken_t = {i for i, _ in pairs}
    extras = []
    for j in range(F):
        if j in taken_f:
            continue
        cand = [i for i in range(T) if match[i, j] and i in taken_t]
        if cand:
            extras.append((max(cand, key=lambda i: iou[i, j]), j))
    return sorted(pairs), extras


@dataclass(frozen=True)
class OffsetEstimate:
    """x offset of a run against the reference (x_run = x_ref + offset_m)."""

    offset_m: float
    pairs: int
    spread_m: float | None
    coarse_m: float
    method: str
    #: Robust (Theil-Sen) slope of the pairs' x differences along x, m per m: an odometry
    #: scale error shows here; None under 4 confident pairs or 5 m of span.
    trend_m_per_m: float | None = None
    span_m: float | None = None

    @property
    def drift_m(self) -> float | None:
        """How much the offset changes over the span of the pairs (trend x span)."""
        if self.trend_m_per_m is None or self.span_m is None:
            return None
        return self.trend_m_per_m * self.span_m

    def to_json(self) -> dict[str, Any]:
        return {
            "offset_m": self.offset_m,
            "pairs": self.pairs,
            "spread_m": self.spread_m,
            "coarse_m": self.coarse_m,
            "method": self.method,
            "trend_m_per_m": self.trend_m_per_m,
            "drift_m": self.drift_m,
        }


def _centres(ps: Sequence[WallPatch]) -> list[tuple[float, float]]:
    return [p.centre for p in ps]


def estimate_offset(
    ref: Sequence[WallPatch],
    run: Sequence[WallPatch],
    config: HistoryConfig | None = None,
    run_centres: Sequence[tuple[float, float]] | None = None,
) -> OffsetEstimate:
    """Constant x offset between reference patches (tracks, reference x) and a run's patches
    (its own x), robust to misses, new defects and a few wrong pairs (module docstring)."""
    cfg = config or HistoryConfig()
    rc = list(run_centres) if run_centres is not None else _centres(run)
    fc = _centres(ref)
    if not ref or not run:
        return OffsetEstimate(0.0, 0, None, 0.0, "none: no findings to compare; 0 assumed")
    # Candidate shifts: x differences of patches that overlap around the wall, on a grid;
    # only the best supported few (by pairs within two grid steps) are scored in full.
    dxs_all = [
        qx - px
        for p, (px, _) in zip(ref, fc, strict=True)
        for q, (qx, _) in zip(run, rc, strict=True)
        if abs(qx - px) <= cfg.max_offset_m
        and (
            arc_overlap(p.a_start, p.a_end, q.a_start, q.a_end) > 0.0
            or p.a_end == p.a_start
            or q.a_end == q.a_start
        )
    ]
    step = cfg.offset_step_m
    grid = {round(dx / step) * step for dx in dxs_all}
    support = {c: sum(abs(dx - c) <= 2 * step for dx in dxs_all) for c in grid}
    cand = {0.0, *sorted(grid, key=lambda c: (-support[c], abs(c)))[: cfg.offset_candidates]}

    def pairs_at(c: float) -> tuple[list[tuple[int, int]], NDArray[np.float64]]:
        moved = [q.shifted(-c) for q in run]
        mc = [(x - c, a) for x, a in rc]
        m, iou = _match_both_ways(ref, fc, moved, mc, cfg.iou_min)
        return assign(m, iou)[0], iou

    scored = []
    for c in sorted(cand, key=abs):  # ties go to the smaller shift
        pairs, iou = pairs_at(c)
        scored.append((len(pairs), float(sum(iou[i, j] for i, j in pairs)), -abs(c), c))
    # Most one-to-one matches first, then the larger summed IoU, then the smaller shift.
    best = max(scored)
    coarse = best[3]
    if best[0] < cfg.min_offset_pairs:
        return OffsetEstimate(
            0.0,
            best[0],
            None,
            coarse,
            f"none: fewer than {cfg.min_offset_pairs} findings match across the runs; 0 assumed",
        )
    offset, n_conf, spread = coarse, 0, None
    method = "coarse vote only (no confident pairs)"
    trend = span = None
    for _ in range(3):  # refine: re-match at the refined offset until it settles
        pairs, iou = pairs_at(offset)
        conf = [(i, j) for i, j in pairs if iou[i, j] >= cfg.confident_iou]
        if len(conf) < cfg.min_offset_pairs:
            break
        dxs = [rc[j][0] - fc[i][0] for i, j in conf]
        new = float(np.median(dxs))
        n_conf = len(conf)
        spread = float(np.median(np.abs(np.asarray(dxs) - new)))
        method = "median of x differences of confident pairs"
        xs = [fc[i][0] for i, _ in conf]
        if len(conf) >= 4 and max(xs) - min(xs) >= 5.0:
            from scipy.stats import theilslopes

            trend, span = float(theilslopes(dxs, xs)[0]), float(max(xs) - min(xs))
        if abs(new - offset) < 1e-6:
            break
        offset = new
    return OffsetEstimate(float(offset), n_conf or best[0], spread, coarse, method, trend, span)


# -- tracking ------------------------------------------------------------------------------
@dataclass
class TrackEntry:
    """A track in one run."""

    run: int
    status: str
    finding_id: str | None = None
    also: list[str] = field(default_factory=list)
    label: str | None = None
    kind: str | None = None
    description: str | None = None
    x_m: float | None = None
    x_ref_m: float | None = None
    clock: float | None = None
    clock_label: str | None = None
    area_m2: float | None = None
    size_m: tuple[float, float] | None = None
    area_ratio: float | None = None
    extent_ratio: tuple[float | None, float | None] | None = None
    iou_with_previous: float | None = None
    label_change: tuple[str | None, str | None] | None = None
    coverage: float | None = None
    covered_by: str | None = None

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "run": self.run,
            "status": self.status,
            "finding_id": self.finding_id,
            "also": list(self.also),
            "label": self.label,
            "kind": self.kind,
            "description": self.description,
            "x_m": self.x_m,
            "x_ref_m": self.x_ref_m,
            "clock": self.clock,
            "clock_label": self.clock_label,
            "area_m2": self.area_m2,
            "size_m": list(self.size_m) if self.size_m else None,
            "area_ratio": self.area_ratio,
            "extent_ratio": list(self.extent_ratio) if self.extent_ratio else None,
            "iou_with_previous": self.iou_with_previous,
            "label_change": (
                {"from": self.label_change[0], "to": self.label_change[1]}
                if self.label_change
                else None
            ),
            "coverage": self.coverage,
            "covered_by": self.covered_by,
        }
        return d


@dataclass
class Track:
    """One wall patch followed through the runs; ``patch`` is its latest seen patch in the
    reference (first run's) x."""

    id: str
    patch: WallPatch
    first_run: int
    entries: list[TrackEntry] = field(default_factory=list)

    @property
    def status(self) -> str:
        return self.entries[-1].status

    @property
    def last_seen(self) -> TrackEntry | None:
        return next((e for e in reversed(self.entries) if e.status in SEEN_STATUSES), None)

    @property
    def label_changes(self) -> list[dict[str, Any]]:
        return [
            {"run": e.run, "from": e.label_change[0], "to": e.label_change[1]}
            for e in self.entries
            if e.label_change
        ]

    def to_json(self) -> dict[str, Any]:
        seen = self.last_seen
        first = next(e for e in self.entries if e.status in SEEN_STATUSES)
        growth = (
            seen.area_m2 / first.area_m2
            if seen and seen.area_m2 and first.area_m2 and first.area_m2 > 0
            else None
        )
        return {
            "id": self.id,
            "status": self.status,
            "first_run": self.first_run,
            "last_seen_run": seen.run if seen else None,
            "kind": seen.kind if seen else None,
            "label": seen.label if seen else None,
            "x_ref_m": self.patch.centre[0],
            "clock": seen.clock if seen else None,
            "clock_label": seen.clock_label if seen else None,
            "patch_ref": {
                "x_min_m": self.patch.x_min,
                "x_max_m": self.patch.x_max,
                "angle_start_rad": self.patch.a_start,
                "angle_end_rad": self.patch.a_end,
            },
            "area_growth_since_first": growth,
            "ever_confirmed": any(e.label in POSITIVE_LABELS for e in self.entries),
            "label_changes": self.label_changes,
            "entries": [e.to_json() for e in self.entries],
        }


@dataclass
class History:
    """The result of :func:`track_history`."""

    runs: list[RunRecord]
    offsets: list[OffsetEstimate]
    tracks: list[Track]
    unplaced: list[list[str]]
    config: HistoryConfig
    order: str = "as given"
    notes: list[str] = field(default_factory=list)

    def counts(self, run: int) -> dict[str, int]:
        c = Counter(e.status for t in self.tracks for e in t.entries if e.run == run)
        return {s: c.get(s, 0) for s in STATUSES}

    def to_json(self) -> dict[str, Any]:
        runs = []
        for k, (r, o) in enumerate(zip(self.runs, self.offsets, strict=True)):
            runs.append(
                {
                    "index": k,
                    "mission_id": r.name,
                    "path": r.path,
                    "started": r.started.isoformat() if r.started else None,
                    "scene": r.scene,
                    "findings": len(r.findings),
                    "unplaced_findings": self.unplaced[k],
                    "images": {
                        "frames": sum(v.kind == "frame" for v in r.views),
                        "closeups": sum(v.kind == "closeup" for v in r.views),
                    },
                    "radius_m": r.circle.radius_m,
                    "offset": o.to_json(),
                    "counts": self.counts(k),
                    "notes": list(r.notes),
                }
            )
        latest = len(self.runs) - 1
        return {
            "schema": HISTORY_SCHEMA,
            "order": self.order,
            "runs": runs,
            "offsets_m": [o.offset_m for o in self.offsets],
            "tracks": [t.to_json() for t in self.tracks],
            "counts": {
                "tracks": len(self.tracks),
                "per_run": [self.counts(k) for k in range(len(self.runs))],
                "latest": self.counts(latest),
            },
            "flagged": {
                "new": [t.id for t in self.tracks if t.status == "new"],
                "grown": [t.id for t in self.tracks if t.status == "grown"],
                "label_changed": [
                    t.id for t in self.tracks if t.entries[-1].label_change is not None
                ],
            },
            "settings": {k: getattr(self.config, k) for k in self.config.__dataclass_fields__},
            "notes": list(self.notes),
        }


def order_runs(runs: Sequence[RunRecord]) -> tuple[list[RunRecord], str]:
    """Runs by mission start time when every run has one, else as given (and say which)."""
    if len(runs) > 1 and all(r.started is not None for r in runs):
        return sorted(runs, key=lambda r: r.started or datetime.min), "by mission start time"
    return list(runs), "as given (a run has no start time)"


def _seen_entry(
    k: int, f: Finding, p: WallPatch, R: float, offset: float, status: str
) -> TrackEntry:
    return TrackEntry(
        run=k,
        status=status,
        finding_id=f.id,
        label=f.label,
        kind=f.kind,
        description=f.description,
        x_m=f.x_m,
        x_ref_m=None if f.x_m is None else f.x_m - offset,
        clock=f.clock,
        clock_label=f.clock_label,
        area_m2=patch_area_m2(p, R),
        size_m=f.size_m,
    )


def _ratio(new: float, old: float) -> float | None:
    return new / old if old > 0 else None


def _progress(
    e: TrackEntry,
    prev: TrackEntry,
    prev_patch: WallPatch,
    p_ref: WallPatch,
    radius_m: float,
    cfg: HistoryConfig,
) -> None:
    """Status of a seen entry against the last entry that saw the track: grown when its area
    or its extent along or around grew by more than ``growth_ratio`` (and the area by more
    than ``min_area_change_m2``, or the extent by its square root), shrunk the other way."""
    e.iou_with_previous = patch_iou(prev_patch, p_ref)
    a0, a1 = prev.area_m2 or 0.0, e.area_m2 or 0.0
    e.area_ratio = _ratio(a1, a0)
    g, dmin = cfg.growth_ratio, cfg.min_area_change_m2
    dlen = math.sqrt(dmin)
    along = (prev_patch.x_max - prev_patch.x_min, p_ref.x_max - p_ref.x_min)
    around = (
        (prev_patch.a_end - prev_patch.a_start) * radius_m,
        (p_ref.a_end - p_ref.a_start) * radius_m,
    )
    e.extent_ratio = (_ratio(along[1], along[0]), _ratio(around[1], around[0]))
    grew = (a1 > a0 * g and a1 - a0 > dmin) or any(
        b > a * g and b - a > dlen for a, b in (along, around)
    )
    shrank = (a1 * g < a0 and a0 - a1 > dmin) or any(
        b * g < a and a - b > dlen for a, b in (along, around)
    )
    if grew and shrank:  # longer but thinner (or the reverse): call it by the area
        grew, shrank = a1 > a0, a1 < a0
    e.status = "grown" if grew else "shrunk" if shrank else "persisting"
    if e.run - 1 != prev.run and e.status == "persisting":
        e.status = "reappeared"
    if prev.label != e.label:
        e.label_change = (prev.label, e.label)


@dataclass
class StepResult:
    """What :func:`advance_tracks` learnt of one run besides the tracks it updated."""

    offset: OffsetEstimate
    unplaced: list[str]
    notes: list[str]


def advance_tracks(
    tracks: list[Track], run: RunRecord, k: int, config: HistoryConfig | None = None
) -> StepResult:
    """One step of :func:`track_history`: match run ``k`` (0 = the reference run) against the
    tracks of runs 0..k-1, appending an entry to every track and new tracks for new findings,
    in place. The archive keeps ``tracks`` in its database and steps one imported run at a
    time; :func:`track_history` steps through all runs at once, with the same result. Per run:
    place its findings, estimate its offset, match them to the tracks, continue the tracks,
    start tracks for the rest."""
    cfg = config or HistoryConfig()
    notes: list[str] = []
    placed, lost = _placed_findings(run)
    patches = [p for _, p in placed]
    centres = [_centre(f, p) for f, p in placed]
    off = _run_offset(k, run, tracks, patches, centres, cfg, notes)
    o = off.offset_m
    moved = [p.shifted(-o) for p in patches]
    mc = [(x - o, a) for x, a in centres]
    m, iou = _match_both_ways(
        [t.patch for t in tracks], _centres([t.patch for t in tracks]), moved, mc, cfg.iou_min
    )
    pairs, extras = assign(m, iou)
    _continue_tracks(k, run, tracks, placed, moved, pairs, extras, o, cfg)
    used = {j for _, j in pairs} | {j for _, j in extras}
    fresh = sorted((j for j in range(len(placed)) if j not in used), key=lambda j: centres[j])
    gone = sum(t.entries[-1].status == "resolved" for t in tracks)
    if k > 0 and min(gone, len(fresh)) >= 2 and len(pairs) < min(gone, len(fresh)):
        notes.append(
            f"run {k + 1} ({run.name}): {gone} resolved and {len(fresh)} new against "
            f"{len(pairs)} matched: are the runs misaligned by more than "
            f"{cfg.max_offset_m:g} m (raise --max-offset) or of different culverts?"
        )
    for j in fresh:
        f, p = placed[j]
        t = Track(f"T{len(tracks) + 1:02d}", moved[j], k)
        t.entries.append(
            _seen_entry(k, f, p, run.circle.radius_m, o, "baseline" if k == 0 else "new")
        )
        tracks.append(t)
    return StepResult(off, lost, notes)


def _check_runs(runs: Sequence[RunRecord]) -> None:
    if len(runs) < 2:
        raise HistoryError(f"history needs two or more runs of the same culvert; got {len(runs)}")
    names = [r.name for r in runs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise HistoryError(
            f"run {', '.join(twice)} given more than once; pass each run folder once"
        )


def _placed_findings(run: RunRecord) -> tuple[list[tuple[Finding, WallPatch]], list[str]]:
    """The run's findings with their wall patch, and the ids of those not placed on the wall."""
    placed: list[tuple[Finding, WallPatch]] = []
    lost: list[str] = []
    for f in run.findings:
        p = finding_patch(f, run.circle.radius_m)
        if p is None:
            lost.append(f.id)
        else:
            placed.append((f, p))
    return placed, lost


def _run_offset(
    k: int,
    run: RunRecord,
    tracks: Sequence[Track],
    patches: Sequence[WallPatch],
    centres: Sequence[tuple[float, float]],
    cfg: HistoryConfig,
    notes: list[str],
) -> OffsetEstimate:
    """Run k's x offset against the tracks so far (the first run is the reference); what
    makes it doubtful goes to ``notes``."""
    if k == 0:
        return OffsetEstimate(0.0, 0, None, 0.0, "reference run")
    if not cfg.estimate_offsets:
        return OffsetEstimate(0.0, 0, None, 0.0, "not estimated (x taken as recorded)")
    off = estimate_offset([t.patch for t in tracks], patches, cfg, centres)
    if off.method.startswith("none"):
        notes.append(f"run {k + 1} ({run.name}): offset not estimated ({off.method})")
    drift = off.drift_m
    if drift is not None and abs(drift) > cfg.max_drift_m:
        notes.append(
            f"run {k + 1} ({run.name}): the offset changes by {drift:+.2f} m over "
            f"{off.span_m:.0f} m of culvert (odometry scale error?); matching uses the "
            "median, so defects far from the middle may not match"
        )
    return off


def _continue_tracks(
    k: int,
    run: RunRecord,
    tracks: Sequence[Track],
    placed: Sequence[tuple[Finding, WallPatch]],
    moved: Sequence[WallPatch],
    pairs: Sequence[tuple[int, int]],
    extras: Sequence[tuple[int, int]],
    offset_m: float,
    cfg: HistoryConfig,
) -> None:
    """Append run k's entry to every track: the matched finding (persisting, grown, ...,
    with any extra findings it also matched), else resolved or not revisited by coverage."""
    R = run.circle.radius_m
    by_track = dict(pairs)
    for i, t in enumerate(tracks):
        prev = t.last_seen
        if i in by_track:
            j = by_track[i]
            f, p = placed[j]
            e = _seen_entry(k, f, p, R, offset_m, "persisting")
            if prev is not None:
                _progress(e, prev, t.patch, moved[j], R, cfg)
            e.also = [placed[jj][0].id for ii, jj in extras if ii == i]
            t.entries.append(e)
            t.patch = moved[j]
        else:
            cov, where = best_coverage(t.patch.shifted(offset_m), run.circle, run.views, cfg)
            t.entries.append(
                TrackEntry(
                    run=k,
                    status="resolved" if cov >= cfg.coverage_min else "not_revisited",
                    label=prev.label if prev else None,
                    kind=prev.kind if prev else None,
                    coverage=cov,
                    covered_by=where,
                )
            )


def track_history(
    runs: Sequence[RunRecord], config: HistoryConfig | None = None, *, reorder: bool = True
) -> History:
    """Track findings through runs of one culvert (module docstring). ``reorder`` sorts the runs
    by start time when all have one. Per run: place its findings, estimate its offset, match
    them to the tracks, continue the tracks, start tracks for the rest."""
    cfg = config or HistoryConfig()
    _check_runs(runs)
    ordered, order = order_runs(runs) if reorder else (list(runs), "as given")
    tracks: list[Track] = []
    offsets: list[OffsetEstimate] = []
    unplaced: list[list[str]] = []
    notes: list[str] = []
    for k, run in enumerate(ordered):
        step = advance_tracks(tracks, run, k, cfg)
        offsets.append(step.offset)
        unplaced.append(step.unplaced)
        notes.extend(step.notes)
    return History(ordered, offsets, tracks, unplaced, cfg, order, notes)
