"""Measurement from calibrated close-ups as pure functions: the wall position and footprint of
every pixel (against closed forms), the renderer's crack coverage (a crack of width w darkens
w of the wall it crosses), crack widths from synthetic ridges of known width (and "below
resolution" under 1.5 px, never a made-up width), and region sizes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.condition.config import MeasurementSpec
from culvert_vision.condition.measure import (
    View,
    measure_crack,
    measure_joint,
    measure_region,
    orientation_class,
)
from culvert_vision.condition.segment import find_ridges, otsu_threshold
from culvert_vision.condition.wallmap import wall_at, wall_map
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.sim.render import crack_coverage

CIRCLE = CulvertCircle(0.6, 0.0, 0.0)


def _facing_wall(f: float = 2320.0, n: int = 400, yaw: float = 0.0) -> View:
    """A camera on the axis looking at the right wall (-y), optionally yawed along the axis."""
    cam = PinholeCamera(n, n, f, f, n / 2, n / 2)
    # Optical axis -y_S (right wall), image x along +x_S, image y down (-z_S).
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = Rz @ R
    return View(cam, T, CIRCLE)


def test_wall_map_at_normal_incidence_is_range_over_focal_length() -> None:
    v = _facing_wall()
    _x, ang, area, J, ok = wall_at(v.camera, v.T_S_C, v.circle, np.array([[200.0, 200.0]]))
    assert ok.all()
    assert ang[0] == pytest.approx(math.pi / 2, abs=1e-3)  # 3 o'clock, the right wall
    gsd = 0.6 / 2320.0
    assert math.sqrt(area[0]) == pytest.approx(gsd, rel=1e-3)
    assert abs(np.linalg.det(J[0])) == pytest.approx(area[0], rel=1e-3)


@settings(max_examples=25, deadline=None)
@given(
    yaw=st.floats(-0.9, 0.9),
    u=st.floats(20, 380),
    v=st.floats(20, 380),
    r=st.floats(0.4, 1.5),
    cy=st.floats(-0.1, 0.1),
)
def test_pixel_area_equals_the_jacobian_determinant(
    yaw: float, u: float, v: float, r: float, cy: float
) -> None:
    view = _facing_wall(yaw=yaw)
    circle = CulvertCircle(r, cy, 0.05)
    _x, _ang, area, J, ok = wall_at(view.camera, view.T_S_C, circle, np.array([[u, v]]))
    if ok[0]:
        assert area[0] == pytest.approx(abs(np.linalg.det(J[0])), rel=2e-3)


def test_wall_map_with_stride_sums_the_areas() -> None:
    v = _facing_wall()
    full = wall_map(v.camera, v.T_S_C, v.circle, (100, 100, 164, 164))
    coarse = wall_map(v.camera, v.T_S_C, v.circle, (100, 100, 164, 164), stride=8)
    assert coarse.valid.shape == (8, 8)
    assert coarse.area_m2.sum() == pytest.approx(full.area_m2.sum(), rel=1e-3)


@settings(max_examples=40, deadline=None)
@given(w=st.floats(1e-5, 5e-3), fp=st.floats(5e-5, 2e-3), off=st.floats(0, 1))
def test_crack_coverage_integrates_to_the_width(w: float, fp: float, off: float) -> None:
    # Pixels of footprint fp across a crack: their coverage times fp adds up to the width.
    centres = (np.arange(-200, 201) + off) * fp
    cov = crack_coverage(
        np.abs(centres).astype(np.float32), np.float32(w), np.full(centres.size, fp, np.float32)
    )
    assert float(cov.sum()) * fp == pytest.approx(w, rel=2e-3, abs=2e-7)
    assert cov.max() <= 1.0


def _line_image(
    width_px: float, n: int = 320, angle_deg: float = 20.0, seed: int = 0
) -> np.ndarray:
    """Linear-light image (n, n, 3) of a wall at 0.4 with a dark straight crack (contrast
    0.9) of ``width_px``, box-filtered as the renderer draws it, plus noise."""
    g = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n] + 0.5
    a = math.radians(angle_deg)
    d = np.abs((xx - n / 2) * math.sin(a) - (yy - n / 2) * math.cos(a))
    cov = crack_coverage(
        d.astype(np.float32).ravel(), np.float32(width_px), np.ones(n * n, np.float32)
    )
    L = 0.4 * (1 - 0.9 * cov.reshape(n, n)) * (1 + 0.02 * g.standard_normal((n, n)))
    return np.repeat(L[..., None], 3, axis=2)


@pytest.mark.parametrize("width_px", [2.0, 3.5, 7.0])
def test_crack_width_of_a_resolved_ridge(width_px: float) -> None:
    v = _facing_wall()
    gsd_mm = 0.6 / 2320 * 1000
    m = measure_crack(_line_image(width_px), v, (40, 40, 360, 360), MeasurementSpec())
    truth = width_px * gsd_mm
    assert m.found and m.width_mm is not None and m.width_below_mm is None
    assert abs(m.width_mm - truth) <= max(0.3 * gsd_mm, 0.15 * truth)
    assert m.width_unc_mm and m.width_unc_mm > 0
    assert m.orientation == "longitudinal" and m.orientation_deg == pytest.approx(20, abs=4)
    # The line crosses the window: length is the chord through it, on the wall.
    assert m.length_mm == pytest.approx(320 / math.cos(math.radians(20)) * gsd_mm, rel=0.15)


def test_a_crack_under_the_resolution_limit_is_reported_as_a_bound() -> None:
    v = _facing_wall()
    gsd_mm = 0.6 / 2320 * 1000
    m = measure_crack(_line_image(0.7), v, (40, 40, 360, 360), MeasurementSpec())
    assert m.found and m.width_mm is None and m.closer_view
    assert m.width_below_mm == pytest.approx(1.5 * gsd_mm, rel=0.05)
    assert "below resolution" in " ".join(m.notes)


def test_no_ridge_on_plain_wall() -> None:
    g = np.random.default_rng(1)
    L = 0.4 * (1 + 0.02 * g.standard_normal((200, 200)))
    rd = find_ridges(L, min_length_px=40)
    assert rd.rc.shape[0] < 40  # nothing long enough to be a crack


def test_orientation_classes() -> None:
    w = np.ones(10)
    assert orientation_class(np.full(10, 5.0), w)[0] == "longitudinal"
    assert orientation_class(np.full(10, 80.0), w)[0] == "circumferential"
    assert orientation_class(np.full(10, 45.0), w)[0] == "diagonal"
    assert orientation_class(np.r_[np.full(5, 5.0), np.full(5, 85.0)], w)[0] == "multiple"


def test_region_size_of_a_red_stain() -> None:
    v = _facing_wall(n=400)
    g = np.random.default_rng(2)
    yy, xx = np.mgrid[0:400, 0:400] + 0.5
    inside = ((xx - 200) / 120) ** 2 + ((yy - 200) / 80) ** 2 < 1
    lin = np.empty((400, 400, 3))
    lin[...] = [0.30, 0.28, 0.25]
    lin[inside] = [0.36, 0.13, 0.035]
    lin *= 1 + 0.03 * g.standard_normal((400, 400, 1))
    m = measure_region(lin, v, (0, 0, 400, 400), "redness", MeasurementSpec())
    gsd_mm = 0.6 / 2320 * 1000
    assert m.found and not m.truncated
    assert m.along_mm == pytest.approx(240 * gsd_mm, rel=0.1)
    assert m.around_mm == pytest.approx(160 * gsd_mm, rel=0.1)
    assert m.area_m2 == pytest.approx(math.pi * 120 * 80 * (gsd_mm / 1000) ** 2, rel=0.12)


def test_otsu_splits_two_classes() -> None:
    v = np.r_[np.full(100, 1.0), np.full(50, 3.0)]
    assert 1.0 < otsu_threshold(v) < 3.0


def _joint_image(width_px: float, n: int = 400, seed: int = 4) -> np.ndarray:
    """A facing wall (image columns along the barrel) crossed by a dark ring-joint gap of
    ``width_px`` at column 180 (box-filtered coverage, 97 % dark, 2 % noise), linear RGB."""
    g = np.random.default_rng(seed)
    cols = np.arange(n) + 0.5
    cov = crack_coverage(
        np.abs(cols - 180.0).astype(np.float32), np.float32(width_px), np.ones(n, np.float32)
    )
    L = 0.4 * (1 - 0.97 * cov[None, :]) * (1 + 0.02 * g.standard_normal((n, n)))
    # Light falling off across the close-up, which the wall's level must follow.
    L *= np.linspace(1.1, 0.85, n)[None, :]
    return np.repeat(L[..., None], 3, axis=2)


@pytest.mark.parametrize("width_px", [2.5, 12.0, 60.0])
def test_joint_gap_width_of_a_resolved_band(width_px: float) -> None:
    v = _facing_wall()
    gsd_mm = 0.6 / 2320 * 1000
    m = measure_joint(_joint_image(width_px), v, (0, 0, 400, 400), MeasurementSpec())
    truth = width_px * gsd_mm
    assert m.found and m.outline == "joint" and m.width_mm is not None, m
    assert m.width_below_mm is None and not m.truncated
    assert abs(m.width_mm - truth) <= max(0.5 * gsd_mm, 0.15 * truth)
    assert m.orientation == "circumferential"
    # Where the gap lies along the barrel: column 180 of the window.
    assert m.x_min_m is not None and m.x_max_m is not None
    centre_x = 0.5 * (m.x_min_m + m.x_max_m)
    assert centre_x == pytest.approx((180 - 200) * gsd_mm / 1000, abs=2 * gsd_mm / 1000)


def test_a_joint_gap_under_the_resolution_limit_is_reported_as_a_bound() -> None:
    v = _facing_wall()
    gsd_mm = 0.6 / 2320 * 1000
    m = measure_joint(_joint_image(0.6), v, (0, 0, 400, 400), MeasurementSpec())
    assert m.found and m.width_mm is None and m.closer_view
    assert m.width_below_mm == pytest.approx(1.5 * gsd_mm, rel=0.05)
    assert "below resolution" in " ".join(m.notes)


@settings(max_examples=20, deadline=None)
@given(q=st.integers(1, 6), h=st.integers(6, 40), w=st.integers(6, 40), seed=st.integers(0, 99))
def test_the_fast_linear_paths_equal_the_float64_reference(
    q: int, h: int, w: int, seed: int
) -> None:
    """The measurement's shortcuts (luminance straight from the LUT, block means per channel
    from the uint8 pixels) give what the full float64 linear image gives, to float32 rounding."""
    from culvert_vision.condition.measure import _block_mean
    from culvert_vision.condition.segment import linear_block_mean, linear_luminance, linear_rgb

    rgb = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    ref = linear_rgb(rgb)
    np.testing.assert_allclose(linear_luminance(rgb), ref.mean(axis=2), rtol=1e-5, atol=1e-7)
    if q <= min(h, w):
        np.testing.assert_allclose(linear_block_mean(rgb, q), _block_mean(ref, q), atol=1e-6)


def test_a_region_measures_the_same_from_srgb_pixels_as_from_linear_light() -> None:
    from culvert_vision.condition.segment import linear_rgb

    v = _facing_wall(n=400)  # 0.26 mm/px: regions are measured on 5 x 5 blocks
    g = np.random.default_rng(5)
    yy, xx = np.mgrid[0:400, 0:400] + 0.5
    inside = ((xx - 200) / 120) ** 2 + ((yy - 200) / 80) ** 2 < 1
    rgb = np.empty((400, 400, 3), np.uint8)
    rgb[...] = [150, 145, 135]
    rgb[inside] = [160, 100, 50]
    noise = g.integers(-6, 7, (400, 400, 1))
    rgb = np.clip(rgb.astype(int) + noise, 0, 255).astype(np.uint8)
    a = measure_region(rgb, v, (0, 0, 400, 400), "redness", MeasurementSpec())
    b = measure_region(linear_rgb(rgb), v, (0, 0, 400, 400), "redness", MeasurementSpec())
    assert a.found and b.found
    assert a.along_mm == pytest.approx(b.along_mm, rel=1e-3)
    assert a.area_m2 == pytest.approx(b.area_m2, rel=1e-3)
