"""The culvert fit, clipping, normals and clock positions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.geometry import (
    CulvertCircle,
    CulvertFitError,
    clip_to_wall,
    clock_position,
    clock_to_angle,
    fit_culvert,
    format_clock,
    inward_normal,
    radial_offset,
    ray_exit_param,
    unroll,
    wall_angle,
    wall_point,
)


def synthetic_culvert(
    rng: np.random.Generator,
    circle: CulvertCircle,
    n_wall: int = 1200,
    arc_deg: float = 360.0,
    arc_start_deg: float = 0.0,
    outlier_fraction: float = 0.0,
    water_z: float | None = None,
    n_water: int = 0,
    noise_m: float = 0.004,
) -> np.ndarray:
    """Wall points on an arc, plus a flat water chord and uniform outliers, shuffled."""
    a = np.deg2rad(arc_start_deg + rng.uniform(0, arc_deg, n_wall))
    wall = wall_point(rng.uniform(0, 8, n_wall), a, circle)
    wall[:, 1:] += rng.normal(0, noise_m, (n_wall, 2))
    parts = [wall]
    if water_z is not None and n_water:
        half = np.sqrt(circle.radius_m**2 - (water_z - circle.center_z_m) ** 2)
        y = rng.uniform(circle.center_y_m - half, circle.center_y_m + half, n_water)
        parts.append(np.stack([rng.uniform(0, 8, n_water), y, np.full(n_water, water_z)], -1))
    n_clean = sum(len(p) for p in parts)
    n_out = round(outlier_fraction / (1 - outlier_fraction) * n_clean)
    if n_out:
        c = np.array([circle.center_y_m, circle.center_z_m])
        out = np.column_stack(
            [
                rng.uniform(0, 8, n_out),
                *(rng.uniform(-1.5, 1.5, (2, n_out)) * circle.radius_m + c[:, None]),
            ]
        )
        parts.append(out)
    pts = np.concatenate(parts)
    return pts[rng.permutation(len(pts))]


TRUTH = CulvertCircle(0.6, 0.05, -0.12)


@pytest.mark.parametrize("seed", range(5))
def test_fit_recovers_culvert_with_outliers_water_and_partial_arc(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # 120-degree arc of the wall the camera sees, a water chord 0.2 m above the invert, and
    # 40% of all points outliers.
    pts = synthetic_culvert(
        rng,
        TRUTH,
        n_wall=900,
        arc_deg=120,
        arc_start_deg=30 + 40 * seed,
        outlier_fraction=0.4,
        water_z=TRUTH.center_z_m - TRUTH.radius_m + 0.2,
        n_water=400,
    )
    fit = fit_culvert(pts, rng=seed)
    assert abs(fit.radius_m - TRUTH.radius_m) < 0.01
    assert (
        np.hypot(fit.circle.center_y_m - TRUTH.center_y_m, fit.circle.center_z_m - TRUTH.center_z_m)
        < 0.01
    )
    assert fit.inliers.shape == (len(pts),)
    # The inliers are the wall, not the water.
    on_wall = np.abs(radial_offset(pts, TRUTH)) < 0.015
    assert (fit.inliers & on_wall).sum() >= 0.9 * fit.inliers.sum()


def test_fit_ignores_non_finite_points_and_keeps_mask_aligned() -> None:
    rng = np.random.default_rng(11)
    pts = synthetic_culvert(rng, TRUTH, n_wall=500)
    pts[::10] = np.nan
    fit = fit_culvert(pts)
    assert fit.inliers.shape == (len(pts),)
    assert not fit.inliers[::10].any()
    assert abs(fit.radius_m - 0.6) < 0.01


def test_fit_fails_cleanly_on_a_plane_and_on_three_points() -> None:
    rng = np.random.default_rng(2)
    plane = np.column_stack(
        [rng.uniform(0, 5, 800), rng.uniform(-1, 1, 800), rng.uniform(-1, 1, 800)]
    )
    with pytest.raises(CulvertFitError, match=r"culvert wall|points"):
        fit_culvert(plane)
    flat = np.column_stack([rng.uniform(0, 5, 800), rng.uniform(-1, 1, 800), np.full(800, -0.4)])
    with pytest.raises(CulvertFitError):
        fit_culvert(flat)
    with pytest.raises(CulvertFitError, match="only 3"):
        fit_culvert(wall_point([0, 1, 2], [0.0, 1.0, 2.0], TRUTH))


def test_fit_honours_the_x_slice() -> None:
    rng = np.random.default_rng(5)
    near = synthetic_culvert(rng, TRUTH, n_wall=400)
    far = synthetic_culvert(rng, CulvertCircle(0.9, 0.0, 0.0), n_wall=400)
    far[:, 0] += 20.0
    fit = fit_culvert(np.concatenate([near, far]), x_range_m=(0.0, 8.0))
    assert abs(fit.radius_m - 0.6) < 0.01


@settings(max_examples=60)
@given(
    st.floats(0.0, 2 * np.pi, exclude_max=True),
    st.floats(-1.0, 1.0),
    st.floats(0.3, 1.5),
)
def test_clip_normal_and_clock_are_consistent(angle: float, scale: float, r: float) -> None:
    circle = CulvertCircle(r, 0.1, -0.2)
    on = wall_point(3.0, angle, circle)[None, :]
    # Any point on the radial line clips back onto the same wall point.
    centre = np.array([3.0, circle.center_y_m, circle.center_z_m])
    off = centre + (on[0] - centre) * (1.0 + 0.5 * scale)
    np.testing.assert_allclose(clip_to_wall(off[None], circle), on, atol=1e-9)
    n = inward_normal(on, circle)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    np.testing.assert_allclose(on + n * r, centre[None], atol=1e-9)
    np.testing.assert_allclose(wall_angle(on, circle), [angle], atol=1e-9)
    np.testing.assert_allclose(unroll(on, circle), [[3.0, angle]], atol=1e-9)
    assert clock_to_angle(clock_position(on, circle))[0] == pytest.approx(angle, abs=1e-9)


def test_clock_positions_follow_pipe_convention() -> None:
    c = CulvertCircle(0.6, 0.0, 0.0)
    pts = np.array([[0, 0, 0.6], [0, -0.6, 0], [0, 0, -0.6], [0, 0.6, 0]], dtype=float)
    np.testing.assert_allclose(clock_position(pts, c), [12, 3, 6, 9])
    assert format_clock(2.1) == "2 o'clock" and format_clock(2.4) == "2:30"
    assert format_clock(11.9) == "12 o'clock"


@settings(max_examples=60)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(-1.2, 1.2),
    st.floats(0.1, 3.0),
    st.floats(0.0, 0.5),
)
def test_rays_from_inside_leave_through_the_wall(
    az: float, el: float, r: float, frac: float
) -> None:
    circle = CulvertCircle(r, 0.1, -0.2)
    origin = np.array([1.0, circle.center_y_m + frac * r * 0.5, circle.center_z_m - frac * r * 0.5])
    d = np.array([[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]])
    t = ray_exit_param(origin, d, circle)
    if np.hypot(d[0, 1], d[0, 2]) < 1e-3:
        return  # near the axis the exit is kilometres away; the exact axis case is below
    hit = origin + t[0] * d[0]
    assert t[0] > 0
    assert radial_offset(hit[None], circle)[0] == pytest.approx(0.0, abs=1e-9)


def test_a_ray_along_the_axis_never_leaves() -> None:
    circle = CulvertCircle(0.6, 0.0, 0.0)
    t = ray_exit_param(
        [0.0, 0.1, 0.1], [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 1.0]], circle
    )
    assert np.isnan(t[0]) and np.isnan(t[1]) and t[2] > 0
