"""Depth fusion of ROI boxes (paper III-A)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from culvert_vision.config.rig import load_rig
from culvert_vision.geometry import CulvertCircle, apply_transform, invert_transform, radial_offset
from culvert_vision.perception.fusion import (
    DegenerateBoxError,
    box_to_pixels,
    depth_stats,
    fuse_box,
    ray_cylinder_depth,
    ray_plane_depth,
)

RIG = load_rig()
CAM = RIG.camera1
CIRCLE = CulvertCircle(0.6, 0.0, -0.1)


def culvert_depth(x_m: float = 0.0) -> np.ndarray:
    """Exact z-depth of camera-1 looking down a clean culvert (H, W) float32."""
    uv = CAM.pixel_grid().reshape(-1, 2)
    z = ray_cylinder_depth(uv, CAM, RIG.T_S_C1(x_m), CIRCLE)
    return z.reshape(CAM.height, CAM.width).astype(np.float32)


def test_pixel_box_repairs_swapped_and_clamps_past_edge() -> None:
    b = box_to_pixels([0.6, 0.5, 0.2, 0.1], 1280, 720)
    assert b.as_list() == [256, 72, 768, 360]
    assert "swapped x corners" in b.warnings and "swapped y corners" in b.warnings
    c = box_to_pixels([-0.2, 0.9, 0.1, 1.3], 1280, 720)
    assert c.as_list() == [0, 648, 128, 720] and "clamped to the image" in c.warnings


@pytest.mark.parametrize(
    "box, reason",
    [
        ([0.2, 0.2, 0.2, 0.5], "px"),
        ([1.1, 0.2, 1.5, 0.5], "outside"),
        ([np.nan, 0.1, 0.2, 0.3], "NaN"),
        ([0.1, 0.2, 0.3], "4 numbers"),
    ],
)
def test_degenerate_boxes_raise_with_a_reason(box: list[float], reason: str) -> None:
    with pytest.raises(DegenerateBoxError, match=reason):
        box_to_pixels(box, 1280, 720)


@given(st.lists(st.floats(-0.5, 1.5), min_size=4, max_size=4))
def test_pixel_box_always_lies_inside_the_image(b: list[float]) -> None:
    try:
        pb = box_to_pixels(b, 640, 360)
    except DegenerateBoxError:
        return
    assert 0 <= pb.u0 < pb.u1 <= 640 and 0 <= pb.v0 < pb.v1 <= 360


def test_depth_stats_ignore_nan_zero_and_out_of_range() -> None:
    d = np.full((100, 100), 2.0, dtype=np.float32)
    d[:10] = np.nan
    d[10:20] = 0.0
    d[20:30] = 50.0  # beyond the sensor's 20 m
    d[30:40] = 3.0
    s = depth_stats(d, box_to_pixels([0, 0, 1, 1], 100, 100), (0.3, 20.0))
    assert s.n_valid == 7000 and s.fraction_valid == pytest.approx(0.7)
    assert s.median_m == 2.0 and s.min_m == 2.0 and s.max_m == 3.0


def test_all_nan_box_gives_nan_stats_and_a_warning() -> None:
    depth = np.full((CAM.height, CAM.width), np.nan, dtype=np.float32)
    fused = fuse_box([0.4, 0.4, 0.6, 0.6], depth, CAM, RIG.T_S_C1(0.0))
    assert not fused.depth.ok and np.isnan(fused.depth.median_m)
    assert fused.points_S.shape == (0, 3) and fused.outline_S is None
    assert "no valid depth inside the box" in fused.warnings
    # With a culvert fit the box can still be placed on the wall.
    placed = fuse_box([0.4, 0.1, 0.6, 0.3], depth, CAM, RIG.T_S_C1(0.0), circle=CIRCLE)
    assert placed.outline_S is not None
    np.testing.assert_allclose(radial_offset(placed.outline_S, CIRCLE), 0.0, atol=1e-9)


def test_fused_points_lie_on_the_wall_and_reproject_into_the_box() -> None:
    depth = culvert_depth(3.0)
    T = RIG.T_S_C1(3.0)
    box = [0.70, 0.25, 0.85, 0.45]  # on the right wall, ahead
    fused = fuse_box(box, depth, CAM, T, circle=CIRCLE)
    assert fused.depth.ok and fused.depth.fraction_valid > 0.99
    assert len(fused.points_S) > 100
    np.testing.assert_allclose(radial_offset(fused.points_S, CIRCLE), 0.0, atol=1e-4)
    assert np.all(fused.points_S[:, 1] < 0)  # right wall is -y
    uv, _ = CAM.project(apply_transform(invert_transform(T), fused.points_S))
    pb = fused.pixel_box
    assert np.all(
        (uv[:, 0] >= pb.u0) & (uv[:, 0] <= pb.u1) & (uv[:, 1] >= pb.v0) & (uv[:, 1] <= pb.v1)
    )
    assert fused.outline_S is not None and fused.outline_S.shape == (12, 3)


def test_depth_map_of_wrong_size_is_rejected_with_both_sizes() -> None:
    with pytest.raises(ValueError, match="640 x 360"):
        fuse_box([0.1, 0.1, 0.5, 0.5], np.ones((360, 640), np.float32), CAM, RIG.T_S_C1(0.0))


def test_a_box_on_the_standing_water_is_placed_where_the_water_is() -> None:
    # Depth of a culvert with water 0.2 m above the invert: rays that hit the water plane
    # first report the water's depth. The wall ray alone would place the box metres further.
    water_z = CIRCLE.center_z_m - CIRCLE.radius_m + 0.2
    T = RIG.T_S_C1(0.0)
    uv = CAM.pixel_grid().reshape(-1, 2)
    z_wall = ray_cylinder_depth(uv, CAM, T, CIRCLE)
    d_S = CAM.rays(uv) @ T[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        z_water = (water_z - T[2, 3]) / d_S[:, 2]
    z = np.where((z_water > 0) & (z_water < z_wall), z_water, z_wall)
    depth = z.reshape(CAM.height, CAM.width).astype(np.float32)
    box = [0.45, 0.80, 0.55, 0.90]  # low in the image: the water surface ahead
    fused = fuse_box(box, depth, CAM, T, circle=CIRCLE)
    assert fused.outline_S is not None
    centre_uv = np.array([[0.5 * CAM.width, 0.85 * CAM.height]])
    x_water = apply_transform(
        T,
        CAM.backproject(
            centre_uv,
            z_water.reshape(CAM.height, CAM.width)[int(0.85 * CAM.height), CAM.width // 2],
        ),
    )[0, 0]
    x_wall_ray = apply_transform(
        T, CAM.backproject(centre_uv, [ray_cylinder_depth(centre_uv, CAM, T, CIRCLE)[0]])
    )[0, 0]
    assert x_wall_ray - x_water > 0.3  # the trap is real
    assert abs(np.median(fused.outline_S[:, 0]) - x_water) < 0.15


def test_a_box_on_unranged_water_is_placed_on_the_water_plane() -> None:
    # Stereo has no depth on the water nor on dark debris: with the water level known, the box
    # lands where its rays meet the water, not on the submerged wall beyond.
    water_z = CIRCLE.center_z_m - CIRCLE.radius_m + 0.2
    T = RIG.T_S_C1(0.0)
    depth = np.full((CAM.height, CAM.width), np.nan, dtype=np.float32)
    box = [0.45, 0.80, 0.55, 0.90]
    on_wall = fuse_box(box, depth, CAM, T, circle=CIRCLE)
    on_water = fuse_box(box, depth, CAM, T, circle=CIRCLE, water_z_m=water_z)
    assert on_wall.outline_S is not None and on_water.outline_S is not None
    centre_uv = np.array([[0.5 * CAM.width, 0.85 * CAM.height]])
    z = ray_plane_depth(centre_uv, CAM, T, water_z)
    x_water = apply_transform(T, CAM.backproject(centre_uv, z))[0, 0]
    assert abs(np.median(on_water.outline_S[:, 0]) - x_water) < 0.15
    assert np.median(on_wall.outline_S[:, 0]) - x_water > 0.3
