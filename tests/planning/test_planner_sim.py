"""End to end with the simulator: a viewpoint planned for a defect's extent, commanded on the
simulated robot, puts the defect inside camera-2's image (ground-truth mask)."""

from __future__ import annotations

import numpy as np
import pytest

from culvert_vision.geometry import wall_point
from culvert_vision.planning import RoiTarget, plan_viewpoints


@pytest.mark.slow
def test_planned_closeups_frame_the_defects(rig, cfg) -> None:
    sim = pytest.importorskip("culvert_vision.sim")
    scene = sim.load_scene("smoke")
    wanted = [d for d in scene.defects if d.kind in ("rust_staining", "efflorescence")]
    assert wanted, "the smoke scene should hold wall defects"
    rois = []
    for d in wanted:
        xs, a = np.meshgrid(
            np.linspace(d.x_min_m, d.x_max_m, 3), np.linspace(d.angle_start_rad, d.angle_end_rad, 3)
        )
        rois.append(RoiTarget(d.id, wall_point(xs.ravel(), a.ravel(), scene.circle_S)))
    x0 = min(d.x_min_m for d in wanted) - 1.0
    plan = plan_viewpoints(rois, scene.circle_S, x0, rig, cfg)
    robot = sim.make_sim_robot(
        scene,
        rig,
        seed=0,
        start_x_m=x0,
        sensor_noise=False,
        odometry_drift_per_m=0.0,
        stop_error_m=0.0,
    )
    robot.connect()
    ids = [d.id for d in scene.defects]
    cam = rig.camera2
    margin = cfg.margin_fraction * min(cam.width, cam.height)
    try:
        for d, res in zip(wanted, plan.rois, strict=True):
            assert res.feasible, res.reason
            robot.base.move_to(res.x_m)
            robot.pan_tilt.command(res.pan_rad, res.tilt_rad)
            frame = robot.camera2.capture()
            mask = frame.truth["defect_mask"] == ids.index(d.id) + 1
            vv, uu = np.nonzero(mask)
            assert len(uu) > 0.1 * mask.size  # a close-up, not a glimpse
            # The whole defect lies inside the image, about the margin in from the border.
            assert uu.min() >= 0.8 * margin and uu.max() <= cam.width - 0.8 * margin
            assert vv.min() >= 0.8 * margin and vv.max() <= cam.height - 0.8 * margin
    finally:
        robot.disconnect()
