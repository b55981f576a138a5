"""Helpers of the planner tests: ROI patches on the culvert wall, independent projection."""

from __future__ import annotations

import numpy as np

from culvert_vision.geometry import CulvertCircle, Rig, wall_point
from culvert_vision.planning import RoiTarget


def patch(
    circle: CulvertCircle,
    x_m: float,
    angle_rad: float,
    along_m: float,
    around_m: float,
    n: int = 3,
    roi_id: str = "roi",
) -> RoiTarget:
    """An n x n grid of points on the wall: along x and around the circumference."""
    da = around_m / circle.radius_m
    xs, a = np.meshgrid(
        np.linspace(x_m - along_m / 2, x_m + along_m / 2, n),
        np.linspace(angle_rad - da / 2, angle_rad + da / 2, n),
    )
    return RoiTarget(roi_id, wall_point(xs.ravel(), a.ravel(), circle))


def project_all(rig: Rig, pan: float, tilt: float, x: float, pts: np.ndarray) -> tuple:
    """Pixels (M, 2) and depths (M,) of CCF points in camera-2, via the foundation's frames
    (an independent path from the planner's own arithmetic)."""
    from culvert_vision.geometry import apply_transform, invert_transform

    T = rig.T_S_C2(pan, tilt, x)
    return rig.camera2.project(apply_transform(invert_transform(T), pts))
