"""Mosaics of close-ups registered on the wall: a crack longer than any one close-up, drawn
on the wall and imaged by three overlapping synthetic close-ups, is measured whole on the
mosaic; a stain's area across two close-ups too; the mosaic's view maps pixels to the wall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from culvert_vision.condition.config import load_condition_config
from culvert_vision.condition.measure import measure_window
from culvert_vision.condition.mosaic import Tile, build_mosaic
from culvert_vision.condition.wallmap import wall_map
from culvert_vision.config import load_rig
from culvert_vision.geometry import CulvertCircle
from culvert_vision.geometry.camera import PinholeCamera

CIRCLE = CulvertCircle(0.6, 0.0, -0.05)
CAM = PinholeCamera(640, 512, 700.0, 700.0, 320.0, 256.0)
#: The crack: a line along the barrel at this wall angle (3 o'clock), 1.5 m long.
A_CRACK = math.pi / 2
X_CRACK = (1.0, 2.5)


def _paint(x, ang, kind: str):
    """Grey wall (a little texture) with a dark crack line or a dark stain."""
    s = ang * CIRCLE.radius_m
    g = 0.55 + 0.03 * np.sin(x * 300.0) * np.cos(s * 270.0)
    if kind == "crack":
        on = (np.abs(s - A_CRACK * CIRCLE.radius_m) < 0.001) & (x >= X_CRACK[0]) & (x <= X_CRACK[1])
        g = np.where(on, 0.12, g)
    else:
        r = np.hypot((x - 1.6) / 0.35, (s - (A_CRACK - 0.08) * CIRCLE.radius_m) / 0.15)
        g = np.where(r < 1.0, 0.22, g)
    return np.repeat(np.clip(g, 0, 1)[..., None], 3, axis=-1)


def _tile(rig, x_m: float, kind: str) -> Tile:
    """A close-up from x_m panned 75 deg right: it sees the wall from x_m - 0.08 to
    x_m + 0.46 m, 1.13-1.86 rad, at 0.8 mm/px."""
    T = rig.T_S_C2(-math.radians(75.0), 0.0, x_m)
    wm = wall_map(CAM, T, CIRCLE)
    lin = _paint(wm.x_m, np.mod(wm.angle_rad, 2 * math.pi), kind)
    srgb = np.where(lin <= 0.0031308, lin * 12.92, 1.055 * lin ** (1 / 2.4) - 0.055)
    return Tile(np.round(srgb * 255).astype(np.uint8), CAM, T, f"x{x_m}")


@pytest.fixture(scope="module")
def rig():
    return load_rig()


@pytest.mark.slow
def test_a_crack_across_four_close_ups_is_measured_whole(rig) -> None:
    # Each close-up sees 0.54 m of the wall along the barrel: none holds the 1.5 m crack.
    tiles = [_tile(rig, x, "crack") for x in (0.85, 1.3, 1.75, 2.2)]
    a0, a1 = A_CRACK - 0.08, A_CRACK + 0.08
    mos = build_mosaic(tiles, CIRCLE, (0.9, 2.6), (a0, a1), 0.00075)
    H, W = mos.view.shape
    assert mos.covered_share > 0.9
    spec = load_condition_config().measurement
    m = measure_window(mos.rgb, mos.view, (0, 0, W, H), "cracking", spec)
    assert m.found and m.length_mm is not None
    assert abs(m.length_mm - 1500.0) < 0.1 * 1500.0, m.length_mm
    assert m.x_min_m == pytest.approx(X_CRACK[0], abs=0.05)
    assert m.x_max_m == pytest.approx(X_CRACK[1], abs=0.05)
    assert m.orientation == "longitudinal"


def test_a_stain_across_two_close_ups_has_its_area(rig) -> None:
    tiles = [_tile(rig, x, "stain") for x in (1.2, 1.65)]
    mos = build_mosaic(tiles, CIRCLE, (1.15, 2.05), (A_CRACK - 0.4, A_CRACK + 0.25), 0.0015)
    H, W = mos.view.shape
    spec = load_condition_config().measurement
    m = measure_window(mos.rgb, mos.view, (0, 0, W, H), "debris_invert", spec)
    truth = math.pi * 0.35 * 0.15
    assert m.found and m.area_m2 is not None
    assert abs(m.area_m2 - truth) < 0.15 * truth, (m.area_m2, truth)


def test_the_mosaic_view_is_the_unrolled_wall() -> None:
    rgb = np.zeros((8, 10, 3), np.uint8)
    tiles = [Tile(rgb, PinholeCamera(10, 8, 5.0, 5.0, 5.0, 4.0), np.eye(4))]
    mos = build_mosaic(tiles, CIRCLE, (2.0, 3.0), (1.0, 1.5), 0.01)
    assert mos.view.shape == (30, 100)
    x, ang, area, jac, _ = mos.view.wall_at(np.array([[0.0, 0.0], [50.0, 15.0]]))
    assert x == pytest.approx([2.0, 2.5])
    assert ang == pytest.approx([1.0, 1.0 + 0.15 / 0.6])
    assert area == pytest.approx([1e-4, 1e-4])
    assert jac[0] == pytest.approx(np.diag([0.01, 0.01]))
    wm = mos.view.wall_map((0, 0, 100, 30), stride=5)
    assert wm.x_m.shape == (6, 20)
    assert wm.area_m2[0, 0] == pytest.approx(0.05**2)
