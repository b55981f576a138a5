"""The pure computations of a waypoint: culvert fit, depth fusion of the proposal's boxes,
ROI placement on the wall (unrolled extent, centre, size, clock) and the viewpoint plan.

No I/O: the runner calls these with a frame in memory and journals what they return.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.core.observation import Camera1Frame
from culvert_vision.geometry.culvert import (
    CulvertCircle,
    CulvertFitError,
    clock_position,
    estimate_water_z,
    fit_culvert,
    unroll,
    wall_point,
)
from culvert_vision.geometry.rig import Rig
from culvert_vision.geometry.transforms import apply_transform
from culvert_vision.geometry.wallpatch import WallPatch
from culvert_vision.mission.controller import roi_id
from culvert_vision.mission.records import (
    Extent,
    FitRecord,
    Hypothesis,
    PlanRecord,
    RoiRecord,
    StopRecord,
    TileRecord,
    ViewpointRecord,
)
from culvert_vision.perception.fusion import (
    DegenerateBoxError,
    fuse_box,
    valid_depth_mask,
)
from culvert_vision.planning.types import RoiTarget
from culvert_vision.seeding import rng_for

#: (rois, circle, robot_x_m, rig) -> object with ``.rois`` (ViewpointResult-like) and
#: ``.schedule`` (Stop-like): the planner contract of ``culvert_vision.planning``.
PlanFn = Callable[[Sequence[Any], CulvertCircle, float, Rig], Any]


def circle_of(fit: FitRecord) -> CulvertCircle:
    return CulvertCircle(fit.radius_m, fit.center_y_m, fit.center_z_m)


def frame_points_S(frame: Camera1Frame, rig: Rig, stride: int = 6) -> NDArray[np.float64]:
    """Valid depth pixels of a frame on a regular stride, in the CCF: (N, 3)."""
    if frame.depth is None:
        return np.zeros((0, 3))
    d = np.asarray(frame.depth, dtype=np.float64)[::stride, ::stride]
    vs, us = np.mgrid[0 : frame.camera.height : stride, 0 : frame.camera.width : stride]
    m = valid_depth_mask(d, rig.depth_range_m)
    uv = np.stack([us[m] + 0.5, vs[m] + 0.5], -1)
    return apply_transform(frame.T_S_C1, frame.camera.backproject(uv, d[m]))


def fit_section(
    frame: Camera1Frame,
    rig: Rig,
    waypoint: int,
    fallback: FitRecord,
    seed: int,
    *,
    slice_m: tuple[float, float] = (0.5, 8.0),
) -> FitRecord:
    """RANSAC fit of the culvert in the frame's local depth (a slice ahead of the robot); on
    failure the fallback (last good fit or the nominal section), with the reason recorded."""
    pts = frame_points_S(frame, rig)
    x0 = frame.x_m
    try:
        fit = fit_culvert(
            pts,
            x_range_m=(x0 + slice_m[0], x0 + slice_m[1]),
            rng=rng_for(seed, "culvert-fit", waypoint),
        )
    except CulvertFitError as exc:
        return FitRecord(
            waypoint,
            fallback.radius_m,
            fallback.center_y_m,
            fallback.center_z_m,
            fallback.source,
            warning=f"culvert fit failed ({exc}); using the {fallback.source} section "
            f"(diameter {2 * fallback.radius_m:.2f} m)",
        )
    c = fit.circle
    ahead = (pts[:, 0] >= x0 + slice_m[0]) & (pts[:, 0] <= x0 + slice_m[1])
    return FitRecord(
        waypoint,
        c.radius_m,
        c.center_y_m,
        c.center_z_m,
        "fit",
        fit.rms_m,
        fit.arc_deg,
        fit.n_inliers,
        water_z_m=estimate_water_z(pts[ahead], c),
    )


def patch_extent(outline_S: NDArray[np.float64], circle: CulvertCircle) -> Extent:
    """Smallest unrolled patch (x range, arc) that holds the outline points (N, 3) in S."""
    xa = unroll(outline_S, circle)
    p = WallPatch.covering(xa[:, 0], xa[:, 1])
    return Extent(p.x_min, p.x_max, p.a_start, p.a_end)


def place_roi(
    waypoint: int,
    index: int,
    hyp: Hypothesis,
    frame: Camera1Frame,
    circle: CulvertCircle,
    rig: Rig,
    water_z_m: float | None = None,
) -> RoiRecord:
    """Fuse one hypothesis with the frame's depth and place it on the wall."""
    rid = roi_id(waypoint, index)
    if frame.depth is None:
        depth = np.full((frame.camera.height, frame.camera.width), np.nan, dtype=np.float32)
    else:
        depth = frame.depth
    try:
        fused = fuse_box(
            hyp.box,
            depth,
            frame.camera,
            frame.T_S_C1,
            circle=circle,
            water_z_m=water_z_m,
            depth_range_m=rig.depth_range_m,
        )
    except DegenerateBoxError as exc:
        return RoiRecord(
            rid, waypoint, index, hyp, (), None, None, None, None, None, (f"not placed: {exc}",)
        )
    warnings = list(fused.warnings)
    med = float(fused.depth.median_m) if fused.depth.ok else None
    outline_S = fused.outline_S
    if outline_S is None or len(outline_S) == 0:
        warnings.append("not placed: neither depth nor the culvert fit puts the box on the wall")
        return RoiRecord(
            rid, waypoint, index, hyp, (), None, None, None, None, med, tuple(warnings)
        )
    outline = np.asarray(outline_S, dtype=np.float64)
    ext = patch_extent(outline, circle)
    x_mid = 0.5 * (ext.x_min_m + ext.x_max_m)
    a_mid = 0.5 * (ext.angle_start_rad + ext.angle_end_rad)
    centre = wall_point(x_mid, a_mid, circle)
    clock = float(clock_position(centre[None, :], circle)[0])
    size = (ext.x_max_m - ext.x_min_m, (ext.angle_end_rad - ext.angle_start_rad) * circle.radius_m)
    pts = tuple((float(p[0]), float(p[1]), float(p[2])) for p in outline)
    return RoiRecord(
        rid,
        waypoint,
        index,
        hyp,
        pts,
        (float(centre[0]), float(centre[1]), float(centre[2])),
        ext,
        (float(size[0]), float(size[1])),
        clock,
        med,
        tuple(warnings),
    )


def place_rois(
    waypoint: int, hyps: Sequence[Hypothesis], frame: Camera1Frame, fit: FitRecord, rig: Rig
) -> tuple[RoiRecord, ...]:
    circle = circle_of(fit)
    return tuple(
        place_roi(waypoint, i, h, frame, circle, rig, fit.water_z_m) for i, h in enumerate(hyps)
    )


def tile_records(tiles: Sequence[Any]) -> tuple[TileRecord, ...]:
    """Journal records of a planner's tiles (``planning.TileResult``-like)."""
    return tuple(
        TileRecord(
            str(t.id),
            bool(t.feasible),
            None if t.reason is None else str(t.reason),
            float(t.pan_rad),
            float(t.tilt_rad),
            float(t.x_m),
            Extent(
                float(t.x_min_m), float(t.x_max_m), float(t.angle_start_rad), float(t.angle_end_rad)
            ),
            float(t.covered_share),
        )
        for t in tiles
    )


def plan_record(
    waypoint: int,
    rois: Sequence[RoiRecord],
    fit: FitRecord,
    robot_x_m: float,
    rig: Rig,
    plan_fn: PlanFn,
    *,
    merge_stops: bool = True,
) -> PlanRecord:
    """Run the planner for placed ROIs and turn its answer into journal records.

    With ``merge_stops`` the planner's schedule is used (several ROIs per close-up where one
    image frames them); without, each feasible ROI gets a stop of its own.
    """
    targets = [RoiTarget(r.id, np.asarray(r.outline_S, dtype=np.float64)) for r in rois if r.placed]
    if not targets:
        return PlanRecord(waypoint, (), ())
    result = plan_fn(targets, circle_of(fit), robot_x_m, rig)
    vps = tuple(
        ViewpointRecord(
            str(v.id),
            bool(v.feasible),
            None if v.reason is None else str(v.reason),
            float(v.pan_rad),
            float(v.tilt_rad),
            float(v.x_m),
            float(v.cost),
            {str(k): float(t) for k, t in dict(v.terms).items()},
            tile_records(getattr(v, "tiles", ())),
            None if getattr(v, "covered_share", None) is None else float(v.covered_share),
        )
        for v in result.rois
    )
    feasible = {v.roi_id: v for v in vps if v.feasible}
    stops: list[StopRecord] = []
    schedule = list(getattr(result, "schedule", None) or []) if merge_stops else []
    if schedule:
        for s in sorted(schedule, key=lambda s: float(s.x_m)):
            ids = tuple(str(i) for i in s.roi_ids if str(i) in feasible)
            if ids:
                stops.append(
                    StopRecord("", waypoint, float(s.x_m), float(s.pan_rad), float(s.tilt_rad), ids)
                )
    else:
        for v in sorted(feasible.values(), key=lambda v: (v.x_m, v.roi_id)):
            stops.append(StopRecord("", waypoint, v.x_m, v.pan_rad, v.tilt_rad, (v.roi_id,)))
    stops = [
        StopRecord(f"W{waypoint:02d}-S{i + 1}", s.waypoint, s.x_m, s.pan_rad, s.tilt_rad, s.roi_ids)
        for i, s in enumerate(stops)
    ]
    return PlanRecord(waypoint, vps, tuple(stops))
