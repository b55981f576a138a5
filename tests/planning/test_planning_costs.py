"""The cost terms: what each one rewards, agreement between the grid evaluator, the general
evaluator and the per-pose reference, and the keep-out's segment-box test."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from planning_helpers import patch

from culvert_vision.geometry import CulvertCircle, Rig
from culvert_vision.planning import PlannerConfig
from culvert_vision.planning.costs import (
    CostModel,
    camera_centre_S,
    make_batch,
    pose_terms,
    rotation_S_C2,
    segments_hit_box,
)
from culvert_vision.planning.optimizer import Grid, evaluate_grid
from culvert_vision.planning.reference import _loop_j1


def _terms(rig: Rig, cfg: PlannerConfig, circle: CulvertCircle, roi, pose) -> dict[str, float]:
    cm = CostModel.build(rig, cfg)
    b = make_batch([roi.points_S], circle, cfg.max_points)
    pan, tilt, x = (np.array([[v]]) for v in pose)
    terms, _ = pose_terms(pan, tilt, x, b, cm)
    return dict(
        zip(("coverage", "centering", "size", "obliquity", "range"), terms[:, 0, 0], strict=True)
    )


def test_rotation_and_centre_match_the_rig(rig: Rig, cfg: PlannerConfig) -> None:
    rng = np.random.default_rng(1)
    pan, tilt, x = rng.uniform(-1, 1, 20), rng.uniform(-0.4, 0.4, 20), rng.uniform(0, 5, 20)
    cm = CostModel.build(rig, cfg)
    np.testing.assert_allclose(rotation_S_C2(pan, tilt), rig.R_S_C2(pan, tilt), atol=1e-12)
    np.testing.assert_allclose(
        camera_centre_S(pan, tilt, x, cm), rig.camera2_centre_S(pan, tilt, x), atol=1e-12
    )


def test_terms_reward_what_the_paper_says(rig: Rig, cfg: PlannerConfig, circle) -> None:
    # A small ROI on the right wall at gimbal height, seen head-on-ish from 0.65 m.
    roi = patch(circle, 2.0, np.pi / 2, 0.1, 0.1)
    good = _terms(rig, cfg, circle, roi, (np.deg2rad(-60), np.deg2rad(5), 1.66))
    assert good["coverage"] < 1e-6 and good["centering"] < 0.01 and good["range"] < 0.01
    # Looking straight ahead: the ROI leaves the image, the view is grazing.
    away = _terms(rig, cfg, circle, roi, (0.0, 0.0, 1.66))
    assert away["coverage"] > 0.5 and away["obliquity"] > good["obliquity"] + 0.5
    # Backing off: the range term grows, the ROI shrinks.
    far = _terms(rig, cfg, circle, roi, (np.deg2rad(-60), np.deg2rad(5), 1.2))
    assert far["range"] > good["range"] + 0.05


def test_points_behind_the_camera_cost_more_than_any_in_the_image(rig, cfg, circle) -> None:
    roi = patch(circle, 2.0, np.pi / 2, 0.1, 0.1)
    cm = CostModel.build(rig, cfg)
    # Poses turned ever further away from the ROI: coverage must only grow (no pose that
    # looks away can win because its points went behind the camera).
    pans = np.deg2rad(np.linspace(-60, 60, 25))
    b = make_batch([roi.points_S], circle, 24)
    terms, edge = pose_terms(pans[None], np.zeros((1, 25)), np.full((1, 25), 2.2), b, cm)
    cov = terms[0, 0]
    assert np.all(np.diff(cov[8:]) > -1e-9)
    assert cov[-1] > 10 * cfg.margin_fraction  # far outside
    assert np.isneginf(edge[0, -1])


def test_grid_evaluator_agrees_with_the_general_one(rig, cfg, circle) -> None:
    rois = [patch(circle, 1.5, a, 0.2, 0.15, roi_id=str(a)) for a in (0.3, 1.6, 2.9, 4.4)]
    b = make_batch([r.points_S for r in rois], circle, 24)
    cm = CostModel.build(rig, cfg)
    grid = Grid(
        np.deg2rad(np.linspace(-60, 60, 7)),
        np.deg2rad(np.linspace(-22.5, 22.5, 5)),
        np.linspace(-1.0, 0.1, 6),
    )
    ev = evaluate_grid(b, grid, (-10.0, 10.0), cm, want_edge=True, dtype=np.float64)
    x = ev.x[:, None, :].repeat(len(ev.pan), 1).reshape(4, -1)
    pan = np.repeat(ev.pan[:, None], 6, 1).reshape(-1)[None].repeat(4, 0)
    tilt = np.repeat(ev.tilt[:, None], 6, 1).reshape(-1)[None].repeat(4, 0)
    terms, edge = pose_terms(pan, tilt, x, b, cm)
    j = np.tensordot(np.asarray(cm.w), terms, axes=1)
    np.testing.assert_allclose(ev.j1.reshape(4, -1), j, rtol=1e-9, atol=1e-9)
    assert ev.edge is not None
    np.testing.assert_allclose(ev.edge.reshape(4, -1), edge, rtol=1e-9, atol=1e-6)
    # float32, the planner's default for the grid, stays close.
    ev32 = evaluate_grid(b, grid, (-10.0, 10.0), cm)
    np.testing.assert_allclose(ev32.j1, ev.j1, rtol=1e-3, atol=1e-4)


def test_vectorised_cost_matches_the_per_pose_reference(rig, cfg, circle) -> None:
    # The per-pose loop goes through rig.T_S_C2 and PinholeCamera.project: an independent
    # path. Compare on poses that keep every point in front of the camera.
    rng = np.random.default_rng(3)
    roi = patch(circle, 2.0, 1.2, 0.2, 0.2)
    cm = CostModel.build(rig, cfg)
    b = make_batch([roi.points_S], circle, 24)
    pts, c, n = b.points[0], b.centre[0], b.normal[0]
    checked = 0
    for _ in range(60):
        pose = (rng.uniform(-1.05, -0.3), rng.uniform(-0.39, 0.39), rng.uniform(0.9, 1.8))
        terms, edge = pose_terms(*(np.array([[v]]) for v in pose), b, cm)
        if not np.isfinite(edge[0, 0]) or edge[0, 0] < -2000:
            continue
        ref = _loop_j1(*pose, pts, c, n, rig, cfg)
        assert np.isclose(float(np.dot(cm.w, terms[:, 0, 0])), ref, rtol=1e-9, atol=1e-12)
        checked += 1
    assert checked > 20


coord = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.tuples(coord, coord, coord), st.tuples(coord, coord, coord))
def test_segment_box_test_agrees_with_dense_sampling(a, b) -> None:
    lo, hi = np.array([-0.5, -0.3, -0.7]), np.array([0.2, 0.3, -0.1])
    pa, pb = np.asarray(a), np.asarray(b)
    hit = bool(segments_hit_box(pa, pb, lo, hi))
    t = np.linspace(0, 1, 4001)[:, None]
    q = pa + t * (pb - pa)
    inside = np.all((q >= lo - 1e-9) & (q <= hi + 1e-9), axis=1)
    if inside.any():
        assert hit
    else:
        # Missing with dense samples but hit: only a graze thinner than the sample spacing.
        if hit:
            gap = np.max(np.maximum(lo - q, q - hi), axis=1).min()
            assert gap < 2e-3
