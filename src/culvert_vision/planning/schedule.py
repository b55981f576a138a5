"""Visit schedule: feasible viewpoints sorted by ascending x (paper III-C), with ROIs that one
pose images together merged into one stop.

A pose serves an ROI when every point of the ROI lies inside the image with the margin, no ray
to it crosses the body keep-out, its range is within ``quality.merge_range_tolerance`` of the
standoff (and inside the range bounds) and the view is at most
``quality.merge_obliquity_slack_deg`` more oblique than the ROI's own viewpoint. Going along
x, an ROI joins the current stop when the stop's pose serves it, when its own pose serves
every ROI of the stop, or when the stop's or its pose, refined (stage 2) for the union of
their points, serves them all.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.rig import Rig
from culvert_vision.planning.config import PlannerConfig
from culvert_vision.planning.costs import CostModel, make_batch, roi_geometry
from culvert_vision.planning.types import RoiTarget, Stop, ViewpointResult

F64 = NDArray[np.float64]


def serves(
    pose: F64,
    roi: RoiTarget,
    circle: CulvertCircle,
    rig: Rig,
    cm: CostModel,
    cfg: PlannerConfig,
    own_obliquity_deg: float = 0.0,
) -> bool:
    """Whether camera-2 at ``pose`` (pan, tilt, x) images ``roi`` within the merge bounds;
    ``own_obliquity_deg`` is the view angle of the ROI's own viewpoint."""
    from culvert_vision.planning.optimizer import _quality

    pts, centre, normal = roi_geometry(roi.points_S, circle)
    q = _quality(np.asarray(pose, dtype=np.float64), pts, centre, normal, rig, cm)
    qb = cfg.quality
    rng = float(q.range_m[0])
    return bool(
        q.edge_px[0] >= cm.margin_px - 0.5
        and not q.occluded[0]
        and qb.min_range_m <= rng <= qb.max_range_m
        and abs(rng - cfg.standoff_m) <= qb.merge_range_tolerance * cfg.standoff_m
        and q.obliquity_deg[0] <= qb.max_obliquity_deg
        and q.obliquity_deg[0] <= own_obliquity_deg + qb.merge_obliquity_slack_deg
    )


def build_schedule(
    rois: Sequence[RoiTarget],
    results: Sequence[ViewpointResult],
    circle: CulvertCircle,
    robot_x_m: float,
    rig: Rig,
    cfg: PlannerConfig,
) -> list[Stop]:
    """Stops in visiting order (ascending x) covering every feasible ROI once."""
    from culvert_vision.planning.optimizer import refine, travel_window

    cm = CostModel.build(rig, cfg)
    bounds = [rig.pan_limits_rad, rig.tilt_limits_rad, travel_window(robot_x_m, cfg)]
    feas = [(roi, res) for roi, res in zip(rois, results, strict=True) if res.feasible]
    feas.sort(key=lambda t: (t[1].x_m, t[1].id))
    # A union wider than the image's footprint at the farthest range a merged stop allows
    # cannot fit one pose: not worth planning.
    qb = cfg.quality
    fov_m = (
        (cm.scale_px - 2 * cm.margin_px)
        / max(cm.fx, cm.fy)
        * min(qb.max_range_m, cfg.standoff_m * (1 + qb.merge_range_tolerance))
    )

    def pose_of(res: ViewpointResult) -> F64:
        return np.array([res.pan_rad, res.tilt_rad, res.x_m])

    own = {res.id: res.terms.get("obliquity_deg", 0.0) for _, res in feas}

    def ok(pose: F64, roi: RoiTarget) -> bool:
        return serves(pose, roi, circle, rig, cm, cfg, own[roi.id])

    groups: list[tuple[F64, list[RoiTarget]]] = []
    for roi, res in feas:
        if cfg.merge and groups:
            pose, members = groups[-1]
            if ok(pose, roi):
                members.append(roi)
                continue
            mine = pose_of(res)
            if all(ok(mine, m) for m in members):  # (its own pose serves it by construction)
                groups[-1] = (mine, [*members, roi])
                continue
            union_pts = np.concatenate([m.points_S for m in (*members, roi)])
            c_all = roi_geometry(union_pts, circle)[0]
            extent = float(np.max(np.linalg.norm(c_all[:, None] - c_all[None], axis=-1)))
            if extent <= fov_m:
                # Stage 2 on the union's points from the stop's pose and from the ROI's own:
                # the union's optimum lies between them, no grid search needed.
                ub = make_batch([union_pts], circle, cfg.max_points)
                merged = None
                for start in (pose, mine):
                    up, _, _ = refine(ub, start, bounds, rig, cm, cfg)
                    if all(ok(up, m) for m in (*members, roi)):
                        merged = up
                        break
                if merged is not None:
                    groups[-1] = (merged, [*members, roi])
                    continue
        groups.append((pose_of(res), [roi]))
    stops = [
        Stop(float(p[2]), float(p[0]), float(p[1]), tuple(m.id for m in members))
        for p, members in groups
    ]
    stops.sort(key=lambda s: s.x_m)
    return stops
