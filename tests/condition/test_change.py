"""A region's change read off an aligned pair of close-ups (condition.change)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage as ndi

from culvert_vision.condition.change import region_change

PX_M2 = 1.5e-3**2  # a block pixel of 1.5 mm on the wall


def _wall(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Linear-light wall (H, W, 3): blotchy texture under a light falling off to one side."""
    H, W = shape
    tex = ndi.gaussian_filter(rng.normal(0, 1, shape), 1.5) * 0.6
    light = np.linspace(1.0, 0.3, W)[None, :] * np.ones((H, 1))
    g = 0.4 * light * np.exp(tex)
    return np.repeat(g[..., None], 3, axis=2)


def _stain(img: np.ndarray, centre: tuple[float, float], r: float, dark: float) -> np.ndarray:
    H, W = img.shape[:2]
    yy, xx = np.mgrid[0:H, 0:W]
    inside = (yy - centre[0]) ** 2 + (xx - centre[1]) ** 2 <= r**2
    out = img.copy()
    out[inside] *= dark
    return out


def _shift(img: np.ndarray, du: int, dv: int) -> np.ndarray:
    """The same wall seen with the camera moved: a feature at (u, v) lands at (u+du, v+dv)."""
    return np.roll(np.roll(img, dv, axis=0), du, axis=1)


@pytest.mark.parametrize("grow", [1.0, 1.3])
def test_region_change_measures_the_growth_of_a_stain_that_fills_its_window(grow: float) -> None:
    rng = np.random.default_rng(3)
    shape = (300, 360)
    wall = _wall(rng, shape)
    before = _stain(wall, (150, 150), 110, 0.45)  # the stain fills most of the window
    after = _stain(wall, (150, 150), 110 * grow, 0.45)
    after = _shift(after + rng.normal(0, 0.004, after.shape), 4, -3)
    near = np.zeros(shape, bool)
    near[40:261, 40:261] = True  # the earlier outline's extent: the stain's bounding box
    area = np.full(shape, PX_M2)
    rc = region_change(before, np.clip(after, 1e-4, None), "dark", 3.3, area, near)
    true_net = np.pi * ((110 * grow) ** 2 - 110**2) * PX_M2
    before_area = np.pi * 110**2 * PX_M2
    # Within 10 % of the stain's area either way (the disc partly leaves the frame).
    assert abs(rc.net_m2 - true_net) < 0.1 * before_area
    assert rc.shift_px == (4, -3)
    if grow == 1.0:
        assert abs(rc.net_m2) < 0.05 * before_area
    else:
        assert rc.net_m2 > 0.25 * before_area


def test_region_change_ignores_changes_away_from_the_defect() -> None:
    rng = np.random.default_rng(5)
    shape = (240, 240)
    wall = _wall(rng, shape)
    before = _stain(wall, (120, 120), 40, 0.5)
    after = _stain(_stain(wall, (120, 120), 40, 0.5), (30, 200), 20, 0.4)  # another stain
    near = np.zeros(shape, bool)
    near[80:161, 80:161] = True
    rc = region_change(before, after, "dark", 3.3, np.full(shape, PX_M2), near)
    assert abs(rc.net_m2) < 0.05 * np.pi * 40**2 * PX_M2


def test_region_change_rejects_mismatched_shapes() -> None:
    a = np.ones((10, 10, 3))
    with pytest.raises(ValueError, match="pair shapes"):
        region_change(a, np.ones((10, 12, 3)), "dark", 3.3, np.ones((10, 10)), a[..., 0] > 0)
