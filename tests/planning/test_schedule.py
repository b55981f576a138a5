"""Visit schedule: ascending x, every feasible ROI served exactly once, merging of ROIs that
one pose images together."""

from __future__ import annotations

import numpy as np
from planning_helpers import patch, project_all

from culvert_vision.geometry import clip_to_wall
from culvert_vision.planning import plan_viewpoints


def test_two_adjacent_small_rois_share_one_stop(rig, cfg, circle) -> None:
    a = patch(circle, 2.0, np.pi / 2, 0.08, 0.08, roi_id="a")
    b = patch(circle, 2.12, np.pi / 2 + 0.15, 0.08, 0.08, roi_id="b")
    plan = plan_viewpoints([a, b], circle, 0.0, rig, cfg)
    assert all(r.feasible for r in plan.rois)
    assert len(plan.schedule) == 1
    stop = plan.schedule[0]
    assert set(stop.roi_ids) == {"a", "b"}
    # The shared pose really images both with the margin.
    m = cfg.margin_fraction * min(rig.camera2.width, rig.camera2.height)
    for roi in (a, b):
        uv, z = project_all(
            rig, stop.pan_rad, stop.tilt_rad, stop.x_m, clip_to_wall(roi.points_S, circle)
        )
        assert np.all(z > 0) and rig.camera2.in_image(uv, margin=m - 0.5).all()


def test_merging_can_be_switched_off(rig, cfg, circle) -> None:
    a = patch(circle, 2.0, np.pi / 2, 0.08, 0.08, roi_id="a")
    b = patch(circle, 2.12, np.pi / 2 + 0.15, 0.08, 0.08, roi_id="b")
    plan = plan_viewpoints([a, b], circle, 0.0, rig, cfg.model_copy(update={"merge": False}))
    assert [s.roi_ids for s in plan.schedule] == [("a",), ("b",)]


def test_distant_rois_get_their_own_stops_in_ascending_x(rig, cfg, circle) -> None:
    rois = [
        patch(circle, 4.0, np.pi / 2, 0.1, 0.1, roi_id="late"),
        patch(circle, 1.5, 3 * np.pi / 2, 0.1, 0.1, roi_id="early"),
        patch(circle, 2.8, 0.0, 0.1, 0.1, roi_id="crown"),
        patch(circle, 0.0, np.pi, 0.2, 0.2, roi_id="under"),  # infeasible
    ]
    plan = plan_viewpoints(rois, circle, 0.0, rig, cfg)
    xs = [s.x_m for s in plan.schedule]
    assert xs == sorted(xs)
    served = [i for s in plan.schedule for i in s.roi_ids]
    assert sorted(served) == ["crown", "early", "late"]  # each feasible ROI exactly once
    assert [s.roi_ids for s in plan.schedule] == [("early",), ("crown",), ("late",)]
    # A stop of a single ROI is that ROI's own viewpoint.
    late = plan.by_id("late")
    assert plan.schedule[-1].x_m == late.x_m and plan.schedule[-1].pan_rad == late.pan_rad


def test_a_row_of_rois_along_one_wall_is_merged_into_fewer_stops(rig, cfg, circle) -> None:
    rois = [patch(circle, 2.0 + 0.1 * i, np.pi / 2, 0.06, 0.06, roi_id=f"r{i}") for i in range(5)]
    plan = plan_viewpoints(rois, circle, 0.0, rig, cfg)
    assert 1 <= len(plan.schedule) <= 3
    assert sorted(i for s in plan.schedule for i in s.roi_ids) == [f"r{i}" for i in range(5)]
