"""The two-stage planner on a synthetic culvert wall: image, centering, range, limits,
keep-out, reasons for infeasible ROIs, stage 2 against its seed, batches."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from planning_helpers import patch, project_all

from culvert_vision.geometry import Box3, CulvertCircle, Rig, clip_to_wall
from culvert_vision.planning import (
    REASON_CODES,
    PlannerConfig,
    RoiTarget,
    plan_viewpoints,
    travel_window,
)
from culvert_vision.planning.costs import CostModel, make_batch
from culvert_vision.planning.optimizer import Grid, _seed_from_grid, evaluate_grid, refine


def direct_pose(rig: Rig, cfg: PlannerConfig, centre: np.ndarray) -> tuple[float, float, float]:
    """The pose whose optical axis passes through the ROI centre at exactly d* (the default
    rig's camera sits on the axis through the gimbal centre), or NaNs if none exists."""
    L = cfg.standoff_m + rig.t_G_C2[0]
    rho2 = centre[1] ** 2 + centre[2] ** 2
    if rho2 > L * L:
        return (np.nan, np.nan, np.nan)
    dx = np.sqrt(L * L - rho2)
    return (float(np.arctan2(centre[1], dx)), float(np.arcsin(-centre[2] / L)), centre[0] - dx)


def check_result(rig, cfg, circle, roi, res, robot_x) -> None:
    """Everything a feasible viewpoint must satisfy, checked through the foundation's frames."""
    cam = rig.camera2
    assert rig.pan_limits_rad[0] - 1e-9 <= res.pan_rad <= rig.pan_limits_rad[1] + 1e-9
    assert rig.tilt_limits_rad[0] - 1e-9 <= res.tilt_rad <= rig.tilt_limits_rad[1] + 1e-9
    lo, hi = travel_window(robot_x, cfg)
    assert lo - 1e-9 <= res.x_m <= hi + 1e-9
    pts = clip_to_wall(roi.points_S, circle)
    uv, z = project_all(rig, res.pan_rad, res.tilt_rad, res.x_m, pts)
    assert np.all(z > 0)
    m = cfg.margin_fraction * min(cam.width, cam.height)
    assert cam.in_image(uv, margin=m - 0.5).all(), uv


wall_case = st.fixed_dictionaries(
    {
        "cz": st.floats(-0.2, 0.0),
        "cy": st.floats(-0.05, 0.05),
        "radius": st.floats(0.55, 0.65),
        "x": st.floats(0.9, 3.0),
        "angle": st.floats(0.0, 2 * np.pi),
        "along": st.floats(0.03, 0.3),
        "around": st.floats(0.03, 0.3),
        "n": st.integers(2, 4),
    }
)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(wall_case)
# found by hypothesis in a clean clone: centred 5.02 % of the width off (the cost trades
# centring against the area target and obliquity), hence a 6 % bound below
@example(
    case={"cz": -0.1875, "cy": 0.03125, "radius": 0.5546875, "x": 1.0, "angle": 1.0,
          "along": 0.25, "around": 0.25, "n": 2}
)  # fmt: skip
def test_viewpoints_frame_centre_and_reach_the_standoff(rig, cfg, case) -> None:
    circle = CulvertCircle(case["radius"], case["cy"], case["cz"])
    roi = patch(circle, case["x"], case["angle"], case["along"], case["around"], case["n"])
    res = plan_viewpoints([roi], circle, 0.0, rig, cfg).rois[0]
    assert res.feasible, res.reason
    check_result(rig, cfg, circle, roi, res, 0.0)
    # Where the geometry allows a head-on view at d* (with a little room to the limits), the
    # planner must find it: centroid near the principal point, range within 10 % of d*.
    cm = CostModel.build(rig, cfg)
    c = make_batch([roi.points_S], circle, 24).centre[0]
    pan, tilt, x = direct_pose(rig, cfg, c)
    slack = np.deg2rad(3.0)
    if (
        np.isfinite(pan)
        and rig.pan_limits_rad[0] + slack <= pan <= rig.pan_limits_rad[1] - slack
        and rig.tilt_limits_rad[0] + slack <= tilt <= rig.tilt_limits_rad[1] - slack
        and x >= travel_window(0.0, cfg)[0]
    ):
        assert abs(res.terms["range_m"] - cfg.standoff_m) <= 0.1 * cfg.standoff_m
        uv, _ = project_all(
            rig, res.pan_rad, res.tilt_rad, res.x_m, clip_to_wall(roi.points_S, circle)
        )
        off = uv.mean(axis=0) - [cm.cx, cm.cy]
        assert abs(off[0]) <= 0.06 * cm.width and abs(off[1]) <= 0.06 * cm.height, off


def test_side_walls_are_seen_at_the_standoff(rig, cfg, circle) -> None:
    for clock in (2.5, 3.0, 3.5, 8.5, 9.0, 9.5):
        roi = patch(circle, 2.0, clock / 12 * 2 * np.pi, 0.15, 0.15)
        res = plan_viewpoints([roi], circle, 0.0, rig, cfg).rois[0]
        assert res.feasible
        assert abs(res.terms["range_m"] - cfg.standoff_m) <= 0.1 * cfg.standoff_m, clock


def test_crown_and_invert_are_feasible_at_the_tilt_limit(rig, cfg, circle) -> None:
    for clock, limit in ((12.0, rig.tilt_limits_rad[0]), (6.0, rig.tilt_limits_rad[1])):
        roi = patch(circle, 2.5, clock / 12 * 2 * np.pi, 0.15, 0.15)
        res = plan_viewpoints([roi], circle, 0.0, rig, cfg).rois[0]
        assert res.feasible, res.reason
        assert res.tilt_rad == pytest.approx(limit, abs=1e-6)
        check_result(rig, cfg, circle, roi, res, 0.0)


def test_roi_under_and_behind_the_gimbal_is_infeasible(rig, cfg, circle) -> None:
    # The invert right below and behind the gimbal, on the robot's own side of the keep-out.
    for x in (0.0, -0.4):
        roi = patch(circle, x, np.pi, 0.2, 0.2, roi_id="under")
        res = plan_viewpoints([roi], circle, 0.0, rig, cfg).rois[0]
        assert not res.feasible
        assert res.reason is not None
        assert res.reason.startswith(("out of reach", "occluded by the robot body")), res.reason


def test_view_through_the_body_is_occluded(rig, cfg, circle) -> None:
    # A body that reaches forward under the gimbal (e.g. a front-mounted payload): the invert
    # just ahead is only visible through it.
    fwd = dataclasses.replace(rig, body_keepout_G=Box3((-1.1, -0.3, -0.7), (0.6, 0.3, -0.12)))
    roi = patch(circle, 0.9, np.pi, 0.1, 0.1, roi_id="invert")
    res = plan_viewpoints([roi], circle, 0.0, fwd, cfg).rois[0]
    assert not res.feasible and res.reason.startswith("occluded by the robot body"), res.reason
    # Without that body it is fine.
    assert plan_viewpoints([roi], circle, 0.0, rig, cfg).rois[0].feasible


def test_no_ray_of_a_feasible_view_crosses_the_keepout(rig, cfg, circle) -> None:
    from culvert_vision.planning.costs import segments_hit_box

    fwd = dataclasses.replace(rig, body_keepout_G=Box3((-1.1, -0.3, -0.7), (0.3, 0.3, -0.12)))
    for clock in (5.0, 6.0, 7.0):
        roi = patch(circle, 1.6, clock / 12 * 2 * np.pi, 0.1, 0.1)
        res = plan_viewpoints([roi], circle, 0.0, fwd, cfg).rois[0]
        if not res.feasible:
            continue
        c = fwd.camera2_centre_S(res.pan_rad, res.tilt_rad, res.x_m)
        shift = np.array([res.x_m, 0.0, 0.0])
        lo = np.asarray(fwd.body_keepout_G.lo) + shift
        hi = np.asarray(fwd.body_keepout_G.hi) + shift
        pts = clip_to_wall(roi.points_S, circle)
        t = np.linspace(0, 1, 200)[:, None, None]
        samples = c + t * (pts[None] - c)
        assert not np.any(np.all((samples > lo) & (samples < hi), axis=-1))
        assert not segments_hit_box(c, pts, lo, hi).any()


def test_reasons_for_other_infeasible_rois(rig, cfg, circle) -> None:
    far = patch(circle, 30.0, np.pi / 2, 0.1, 0.1, roi_id="far")
    big = patch(circle, 2.0, np.pi / 2, 2.5, 0.2, roi_id="big")
    empty = RoiTarget("empty", np.zeros((0, 3)))
    untiled = cfg.model_copy(update={"tiling": cfg.tiling.model_copy(update={"enabled": False})})
    plan = plan_viewpoints([far, big, empty], circle, 0.0, rig, untiled)
    r = {v.id: v for v in plan.rois}
    assert r["far"].reason.startswith("out of reach")
    assert r["big"].reason.startswith("too large")
    assert r["empty"].reason.startswith("no points")
    assert all(not v.feasible for v in plan.rois)
    assert plan.schedule == []
    # A close-focus limit that no reachable pose can keep: too close.
    strict = cfg.model_copy(
        update={
            "standoff_m": 0.9,
            "quality": cfg.quality.model_copy(update={"min_range_m": 0.8}),
            "travel": cfg.travel.model_copy(update={"reverse_tolerance_m": 0.0}),
        }
    )
    beside = patch(circle, 0.1, np.pi / 2, 0.05, 0.05, roi_id="beside")
    res = plan_viewpoints([beside], circle, 0.0, rig, strict).rois[0]
    assert not res.feasible and res.reason.startswith("too close"), res.reason


def test_never_raises_on_odd_geometry(rig, cfg, circle) -> None:
    rng = np.random.default_rng(7)
    rois = [
        RoiTarget(f"r{i}", rng.normal(0, 1, (rng.integers(1, 6), 3)) * [3, 1, 1]) for i in range(6)
    ]
    rois.append(RoiTarget("axis", [[1.0, 0.0, -0.1]]))  # on the culvert axis: pushed to the crown
    plan = plan_viewpoints(rois, circle, 0.0, rig, cfg)
    assert len(plan.rois) == len(rois)
    for v in plan.rois:
        assert v.feasible or v.reason.startswith(REASON_CODES)
        if v.feasible and not v.tiles:  # (a tiled ROI's pose frames one tile: test_tiling)
            roi = next(r for r in rois if r.id == v.id)
            check_result(rig, cfg, circle, roi, v, 0.0)


def test_duplicate_ids_are_refused(rig, cfg, circle) -> None:
    roi = patch(circle, 2.0, 1.0, 0.1, 0.1, roi_id="a")
    with pytest.raises(ValueError, match="unique"):
        plan_viewpoints([roi, roi], circle, 0.0, rig, cfg)


def test_stage2_never_returns_a_worse_cost_than_its_seed(rig, cfg, circle) -> None:
    rng = np.random.default_rng(11)
    cm = CostModel.build(rig, cfg)
    window = travel_window(0.0, cfg)
    bounds = [rig.pan_limits_rad, rig.tilt_limits_rad, window]
    grid = Grid.build(rig, cfg)
    rois = [
        patch(
            circle,
            rng.uniform(1, 3),
            rng.uniform(0, 2 * np.pi),
            rng.uniform(0.05, 0.3),
            rng.uniform(0.05, 0.3),
            roi_id=str(i),
        )
        for i in range(20)
    ]
    batch = make_batch([r.points_S for r in rois], circle, 24)
    ev = evaluate_grid(batch, grid, window, cm)
    gains = []
    for r in range(batch.n):
        seed = _seed_from_grid(ev, r, batch, rig, cm, None)
        assert seed is not None
        _, j2, j2_seed = refine(batch.take([r]), seed, bounds, rig, cm, cfg)
        assert j2 <= j2_seed + 1e-15
        gains.append(j2_seed - j2)
    # And it does refine: the grid seed is improved for most ROIs.
    assert np.count_nonzero(np.asarray(gains) > 1e-6) >= 15


def test_batch_equals_one_at_a_time(rig, cfg, circle) -> None:
    rois = [patch(circle, 1.0 + 0.7 * i, 0.8 * i, 0.15, 0.1, roi_id=f"r{i}") for i in range(4)]
    together = plan_viewpoints(rois, circle, 0.0, rig, cfg).rois
    for roi, t in zip(rois, together, strict=True):
        alone = plan_viewpoints([roi], circle, 0.0, rig, cfg).rois[0]
        assert alone.id == t.id and alone.feasible == t.feasible
        np.testing.assert_allclose(
            [alone.pan_rad, alone.tilt_rad, alone.x_m], [t.pan_rad, t.tilt_rad, t.x_m], atol=1e-6
        )


def test_travel_window_is_respected(rig, cfg, circle) -> None:
    # Robot already past the ideal x of this ROI: the small reverse tolerance still applies.
    roi = patch(circle, 1.8, np.pi / 2, 0.1, 0.1)
    res = plan_viewpoints([roi], circle, 1.5, rig, cfg).rois[0]
    lo, _ = travel_window(1.5, cfg)
    assert res.x_m >= lo - 1e-9
    if res.feasible:
        check_result(rig, cfg, circle, roi, res, 1.5)


def test_dense_rois_are_subsampled_but_checked_in_full(rig, cfg, circle) -> None:
    # A fused outline can hold hundreds of points: the optimiser uses max_points of them
    # (extremes first), the quality check and the figures use all.
    roi = patch(circle, 2.0, 2.0, 0.3, 0.25, n=23)
    assert len(roi.points_S) > cfg.max_points
    res = plan_viewpoints([roi], circle, 0.0, rig, cfg).rois[0]
    assert res.feasible
    check_result(rig, cfg, circle, roi, res, 0.0)
    from culvert_vision.planning.costs import subsample

    sub = subsample(clip_to_wall(roi.points_S, circle), cfg.max_points)
    assert len(sub) == cfg.max_points
    # The subsample spans the ROI: its bounding box is the ROI's.
    full = clip_to_wall(roi.points_S, circle)
    np.testing.assert_allclose(sub[:, 0].min(), full[:, 0].min())
    np.testing.assert_allclose(sub[:, 0].max(), full[:, 0].max())
