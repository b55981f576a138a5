"""Wall coverage: a camera sees the cells in its image at range / (f sqrt(cos)) mm a pixel,
none behind it or out of range; the best of several views is their minimum; shares grow with
the resolution allowed."""

from __future__ import annotations

import math

import numpy as np

from culvert_vision.geometry import CulvertCircle
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.planning.coverage import (
    View,
    WallGrid,
    best_resolution,
    shares,
    under_water,
    view_resolution,
)

CIRCLE = CulvertCircle(0.6, 0.0, 0.0)
CAM = PinholeCamera(800, 800, 1000.0, 1000.0, 400.0, 400.0)


def _looking_right(x: float) -> np.ndarray:
    """Camera on the axis at x, optical axis -y (the right wall, 3 o'clock), image x along +x."""
    T = np.eye(4)
    # columns: x_C = +x_S, y_C = -z_S (down), z_C = -y_S
    T[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
    T[:3, 3] = [x, 0.0, 0.0]
    return T


def test_a_camera_sees_the_wall_it_faces_at_range_over_f() -> None:
    grid = WallGrid.of_length(4.0, 0.05, 72)
    res = view_resolution(View(CAM, _looking_right(2.0), CIRCLE), grid, (0.1, 5.0))
    ix = int(2.0 / 0.05)  # the cell just past x = 2 m
    j = int((math.pi / 2) / (2 * math.pi / 72))  # 3 o'clock
    # Straight on at 0.6 m: 0.6 mm a pixel (cell centres are 2.5 cm / 2.5 deg off the axis).
    assert abs(res[ix, j] - 0.6) < 0.02
    assert np.isinf(res[:, 36]).all()  # the left wall (9 o'clock) is behind the camera
    seen = np.isfinite(res)
    xs = grid.x_centres[np.any(seen, axis=1)]
    # The image spans +-0.4 m at 1 m: +-0.24 m of wall at 0.6 m, around x = 2.
    assert xs.min() > 1.7 and xs.max() < 2.3
    # Out of range: nothing.
    assert np.isinf(view_resolution(View(CAM, _looking_right(2.0), CIRCLE), grid, (0.1, 0.5))).all()


def test_best_is_the_minimum_and_shares_grow() -> None:
    grid = WallGrid.of_length(4.0, 0.05, 72)
    views = [View(CAM, _looking_right(x), CIRCLE) for x in (1.0, 1.2, 3.0)]
    best = best_resolution(views, grid, (0.1, 5.0))
    each = [view_resolution(v, grid, (0.1, 5.0)) for v in views]
    assert np.array_equal(best, np.minimum.reduce(each))
    wall = np.ones(best.shape, bool)
    sh = shares(best, wall, (0.6, 1.0, 2.0))
    assert sh["0.6"] <= sh["1"] <= sh["2"] <= sh["any"] <= 1.0
    assert sh["any"] > 0


def test_cells_under_water() -> None:
    grid = WallGrid.of_length(1.0, 0.5, 12)
    wet = under_water(grid, CIRCLE, -0.45)
    # Only the cells around the invert (6 o'clock: cells 5 and 6 of 12) lie below z = -0.45.
    assert wet.tolist() == [False] * 5 + [True, True] + [False] * 5
    assert not under_water(grid, CIRCLE, None).any()
