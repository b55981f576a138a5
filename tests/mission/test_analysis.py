"""Placing ROIs on the wall: measured depth over wall rays (water), boundary over centre (rings)."""

from __future__ import annotations

import math

import numpy as np

from culvert_vision.config.rig import load_rig
from culvert_vision.geometry.culvert import CulvertCircle, wall_point
from culvert_vision.geometry.transforms import apply_transform, invert_transform
from culvert_vision.mission import analysis
from culvert_vision.mission.records import FitRecord, Hypothesis
from culvert_vision.mission.testing import scripted_robot
from culvert_vision.perception.observation import Camera1Frame

CIRCLE = CulvertCircle(0.6, 0.0, 0.0)


def _frame(water_z: float | None = None) -> Camera1Frame:
    rig = load_rig()
    robot = scripted_robot(rig, CIRCLE, camera1_size=(320, 180))
    robot.connect()
    f = robot.camera1.capture()
    if water_z is None:
        return f
    # A flat water surface at z = water_z hides the invert: the camera measures the water.
    cam = f.camera
    uv = cam.pixel_grid().reshape(-1, 2)
    rays_S = cam.rays(uv) @ f.T_S_C1[:3, :3].T
    o = f.T_S_C1[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (water_z - o[2]) / rays_S[:, 2]
    t = np.where((t > 0) & np.isfinite(t), t, np.inf).reshape(cam.height, cam.width)
    depth = np.minimum(f.depth, t).astype(np.float32)
    return Camera1Frame(f.rgb, depth, cam, f.T_S_C1, f.x_m, f.stamp_s)


def _box_of(frame: Camera1Frame, pts_S: np.ndarray) -> tuple[float, float, float, float]:
    uv, _ = frame.camera.project(apply_transform(invert_transform(frame.T_S_C1), pts_S))
    W, H = frame.camera.width, frame.camera.height
    return (uv[:, 0].min() / W, uv[:, 1].min() / H, uv[:, 0].max() / W, uv[:, 1].max() / H)


def test_a_box_on_the_water_is_placed_where_the_camera_sees_it_not_on_the_submerged_wall() -> None:
    rig = load_rig()
    water_z = -0.6 + 0.2  # 20 cm of water on the invert
    f = _frame(water_z)
    # Debris floating at x = 3.0-3.4 m, around the middle of the water surface.
    X, Y = np.meshgrid(np.linspace(3.0, 3.4, 5), np.linspace(-0.1, 0.1, 5))
    pts = np.stack([X.ravel(), Y.ravel(), np.full(X.size, water_z)], -1)
    hyp = Hypothesis(_box_of(f, pts), "debris", 1.0)
    r = analysis.place_roi(0, 0, hyp, f, CIRCLE, rig)
    assert r.placed and r.extent is not None
    assert r.extent.x_min_m > 2.9 and r.extent.x_max_m < 3.5, r.extent
    assert abs(r.clock_h - 6.0) < 0.75


def test_a_full_ring_box_is_placed_at_the_ring_not_down_the_culvert() -> None:
    rig = load_rig()
    f = _frame()
    ring = wall_point(np.full(72, 4.0), np.linspace(0, 2 * math.pi, 72, endpoint=False), CIRCLE)
    hyp = Hypothesis(_box_of(f, ring), "joint all around", 1.0)
    r = analysis.place_roi(0, 0, hyp, f, CIRCLE, rig)
    assert r.extent is not None
    assert r.extent.x_max_m < 4.3 and r.extent.x_min_m > 2.5, r.extent
    assert r.extent.angle_end_rad - r.extent.angle_start_rad > math.pi  # it goes all around


def test_a_wall_patch_is_placed_on_itself() -> None:
    rig = load_rig()
    f = _frame()
    X, A = np.meshgrid(np.linspace(2.0, 2.4, 5), np.linspace(1.2, 1.6, 5))
    pts = wall_point(X.ravel(), A.ravel(), CIRCLE)
    r = analysis.place_roi(0, 0, Hypothesis(_box_of(f, pts), "stain", 1.0), f, CIRCLE, rig)
    assert r.extent is not None
    assert abs(r.extent.x_min_m - 2.0) < 0.1 and abs(r.extent.x_max_m - 2.4) < 0.1
    assert abs(r.extent.angle_start_rad - 1.2) < 0.1 and abs(r.extent.angle_end_rad - 1.6) < 0.1
    assert r.clock_h is not None and 2.0 < r.clock_h < 3.5


def test_patch_extent_across_the_crown_is_one_short_arc() -> None:
    pts = wall_point(np.array([1.0, 1.2, 1.1]), np.array([2 * math.pi - 0.1, 0.15, 0.0]), CIRCLE)
    e = analysis.patch_extent(pts, CIRCLE)
    assert e.angle_start_rad > math.pi and e.angle_end_rad > 2 * math.pi
    assert abs((e.angle_end_rad - e.angle_start_rad) - 0.25) < 1e-6


def test_fit_section_without_depth_falls_back_with_the_reason() -> None:
    rig = load_rig()
    f = _frame()
    f = Camera1Frame(f.rgb, None, f.camera, f.T_S_C1, f.x_m, f.stamp_s)
    fb = FitRecord(0, 0.61, 0.0, 0.05, "previous")
    out = analysis.fit_section(f, rig, 0, fb, seed=0)
    assert (
        out.source == "previous"
        and out.radius_m == 0.61
        and "culvert fit failed" in (out.warning or "")
    )
    good = analysis.fit_section(_frame(), rig, 0, fb, seed=0)
    assert good.source == "fit" and abs(good.radius_m - 0.6) < 0.01
