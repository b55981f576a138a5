"""The renderer against the scene's geometry: masks where the defects are, depth on the
cylinder within the noise model, close-ups centred on what they aim at."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from culvert_vision.geometry.rig import Rig
from culvert_vision.geometry.transforms import apply_transform
from culvert_vision.perception.fusion import ray_cylinder_depth
from culvert_vision.sim import LightState, Scene, SceneRenderer
from culvert_vision.sim.aim import defect_center_S, view_defect
from culvert_vision.sim.render import SURF_WALL, SURF_WATER, DepthModel, RenderResult
from culvert_vision.sim.robot import FLOOD_G


@pytest.fixture(scope="module")
def renderers(smoke: Scene, culvert110: Scene) -> dict[str, SceneRenderer]:
    return {"smoke": SceneRenderer(smoke, seed=0), "culvert-110": SceneRenderer(culvert110, seed=0)}


def render1(r: SceneRenderer, rig: Rig, x: float, noise: bool = False) -> RenderResult:
    return r.render(
        rig.camera1,
        rig.T_S_C1(x),
        lights=LightState(True, 0.0),
        flood_S=FLOOD_G + np.array([x, 0.0, 0.0]),
        noise_key=("test", x) if noise else None,
        with_depth=True,
        depth_model=DepthModel(range_m=rig.depth_range_m),
    )


def render2(r: SceneRenderer, rig: Rig, pan: float, tilt: float, x: float) -> RenderResult:
    T = rig.T_S_C2(pan, tilt, x)
    return r.render(
        rig.camera2,
        T,
        lights=LightState(True, 1.0),
        flood_S=FLOOD_G + np.array([x, 0.0, 0.0]),
        inspection_S=T[:3, 3],
        inspection_dir_S=T[:3, 2],
    )


def backproject_S(res: RenderResult, camera, T_S_C, sel: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(sel)
    uv = np.stack([u + 0.5, v + 0.5], -1)
    p_C = camera.backproject(uv, res.depth_true[v, u])
    return apply_transform(T_S_C, p_C)


@pytest.mark.parametrize(
    ("name", "x"), [("smoke", 0.0), ("smoke", 3.0), ("culvert-110", 9.0), ("culvert-110", 13.0)]
)
def test_mask_pixels_land_inside_their_defects_extent(
    name: str, x: float, renderers: dict[str, SceneRenderer], small_rig: Rig
) -> None:
    r = renderers[name]
    scene = r.scene
    res = render1(r, small_rig, x)
    seen = [i for i in np.unique(res.mask) if i > 0]
    assert seen, "some defect should be in view"
    for i in seen:
        d = scene.defects[i - 1]
        p_S = backproject_S(res, small_rig.camera1, small_rig.T_S_C1(x), res.mask == i)
        ang = np.mod(
            np.arctan2(
                -(p_S[:, 1] - scene.circle_S.center_y_m), p_S[:, 2] - scene.circle_S.center_z_m
            ),
            2 * np.pi,
        )
        inside = d.contains(p_S[:, 0], ang, margin_rad=2e-3) & (p_S[:, 0] >= d.x_min_m - 2e-3)
        inside &= p_S[:, 0] <= d.x_max_m + 2e-3
        assert inside.mean() > 0.995, (d.id, inside.mean())


def test_defects_in_front_of_the_camera_are_seen(
    renderers: dict[str, SceneRenderer], small_rig: Rig
) -> None:
    r = renderers["smoke"]
    res = render1(r, small_rig, 1.0)
    ids = {r.scene.defects[i - 1].id for i in np.unique(res.mask) if i > 0}
    # Everything within ~8 m ahead and above the water is in camera-1's view.
    assert {"D01", "D02", "D03", "D04"} <= ids


def test_depth_matches_the_cylinder_within_the_noise_model(
    renderers: dict[str, SceneRenderer], small_rig: Rig
) -> None:
    r = renderers["smoke"]
    x = 6.5  # concrete section: no corrugation offsets
    res = render1(r, small_rig, x, noise=True)
    cam = small_rig.camera1
    assert res.depth is not None
    uv = cam.pixel_grid().reshape(-1, 2)
    z_cyl = ray_cylinder_depth(uv, cam, small_rig.T_S_C1(x), r.scene.circle_S).reshape(
        res.depth.shape
    )
    wall = (res.surface == SURF_WALL) & (res.mask == 0) & np.isfinite(res.depth)
    assert wall.mean() > 0.3
    k = DepthModel().k_per_m
    resid = (res.depth[wall] - z_cyl[wall]) / (k * z_cyl[wall] ** 2)
    # Noise of unit-ish std (0.85 correlated + 0.5 white), plus joints' few-mm grooves.
    assert abs(np.median(resid)) < 0.3
    assert 0.6 < np.std(np.clip(resid, -6, 6)) < 1.6
    assert np.mean(np.abs(resid) < 6) > 0.99
    # Holes: no depth on the water, nothing beyond the range.
    assert np.all(np.isnan(res.depth[res.surface == SURF_WATER]))
    assert np.nanmax(res.depth) <= small_rig.depth_range_m[1]


def test_noiseless_depth_is_the_cylinder(
    renderers: dict[str, SceneRenderer], small_rig: Rig
) -> None:
    r = renderers["smoke"]
    x = 6.5
    res = render1(r, small_rig, x, noise=False)
    cam = small_rig.camera1
    uv = cam.pixel_grid().reshape(-1, 2)
    z_cyl = ray_cylinder_depth(uv, cam, small_rig.T_S_C1(x), r.scene.circle_S).reshape(
        res.depth_true.shape
    )
    wall = (res.surface == SURF_WALL) & (res.mask == 0)
    err = np.abs(res.depth_true[wall] - z_cyl[wall])
    assert np.median(err) < 1e-3
    assert np.quantile(err, 0.99) < 0.05  # joint grooves, seen at grazing angles


@pytest.mark.parametrize(
    ("name", "defect_id"),
    [
        ("smoke", "D01"),
        ("smoke", "D02"),
        ("smoke", "D03"),
        ("smoke", "D04"),
        ("culvert-110", "D06"),
        ("culvert-110", "D10"),
    ],
)
def test_closeup_aimed_at_a_defect_shows_it_in_the_centre(
    name: str, defect_id: str, renderers: dict[str, SceneRenderer], small_rig: Rig
) -> None:
    r = renderers[name]
    d = r.scene.defect(defect_id)
    pan, tilt, x = view_defect(small_rig, r.scene, d)
    res = render2(r, small_rig, pan, tilt, x)
    idx = r.scene.defects.index(d) + 1
    H, W = res.mask.shape
    centre = res.mask[H // 2 - 3 : H // 2 + 4, W // 2 - 3 : W // 2 + 4]
    assert np.mean(centre == idx) > 0.5, (defect_id, np.unique(centre))
    # And the optical axis does pass through the defect's centre.
    T = small_rig.T_S_C2(pan, tilt, x)
    p_C = apply_transform(np.linalg.inv(T), defect_center_S(r.scene, d))
    uv, z = small_rig.camera2.project(p_C)
    assert z > 0 and np.allclose(uv, [W / 2, H / 2], atol=1.0)


def test_closeup_at_the_planned_viewpoint_shows_the_roi(
    renderers: dict[str, SceneRenderer], small_rig: Rig
) -> None:
    planning = pytest.importorskip("culvert_vision.planning")
    r = renderers["smoke"]
    d = r.scene.defect("D01")
    from culvert_vision.geometry.culvert import wall_point

    xs = np.linspace(d.x_min_m, d.x_max_m, 4)
    angs = np.linspace(d.angle_start_rad, d.angle_end_rad, 4)
    xx, aa = np.meshgrid(xs, angs)
    pts = wall_point(xx.ravel(), aa.ravel(), r.scene.circle_S)
    plan = planning.plan_viewpoints(
        [planning.RoiTarget("D01", pts)], r.scene.circle_S, d.x_min_m - 2.0, small_rig
    )
    vp = plan.rois[0]
    assert vp.feasible, vp.reason
    res = render2(r, small_rig, vp.pan_rad, vp.tilt_rad, vp.x_m)
    H, W = res.mask.shape
    idx = r.scene.defects.index(d) + 1
    centre = res.mask[H // 2 - H // 8 : H // 2 + H // 8, W // 2 - W // 8 : W // 2 + W // 8]
    assert np.mean(centre == idx) > 0.5


def test_images_look_like_a_dark_culvert_lit_from_the_robot(
    renderers: dict[str, SceneRenderer], small_rig: Rig
) -> None:
    r = renderers["culvert-110"]
    res = render1(r, small_rig, 30.0, noise=True)
    luma = res.rgb.mean(axis=2)
    H, W = luma.shape
    centre = luma[H // 2 - H // 10 : H // 2 + H // 10, W // 2 - W // 10 : W // 2 + W // 10]
    edges = np.concatenate([luma[:, : W // 8].ravel(), luma[:, -W // 8 :].ravel()])
    # The far barrel is dark, the near wall lit; nothing is burnt out in large areas.
    assert centre.mean() < 0.35 * edges.mean()
    assert np.mean(res.rgb == 255) < 0.02
    dark = r.render(small_rig.camera1, small_rig.T_S_C1(30.0), lights=LightState(False, 0.0))
    assert dark.rgb.mean() < 3  # no light but the robot's, deep inside


@settings(max_examples=25, deadline=None)
@given(
    pan=st.floats(-1.0, 1.0),
    tilt=st.floats(-0.39, 0.39),
    x=st.floats(6.3, 9.5),
)
def test_wall_depth_is_the_cylinder_from_any_closeup_pose(
    pan: float, tilt: float, x: float, renderers: dict[str, SceneRenderer], small_rig: Rig
) -> None:
    """Camera-2 anywhere in the concrete barrel: plain wall pixels lie on the cylinder."""
    r = renderers["smoke"]
    cam = small_rig.camera2.scaled(48, 40)
    T = small_rig.T_S_C2(pan, tilt, x)
    res = r.render(cam, T, lights=LightState(True, 1.0), flood_S=FLOOD_G + np.array([x, 0.0, 0.0]))
    uv = cam.pixel_grid().reshape(-1, 2)
    z_cyl = ray_cylinder_depth(uv, cam, T, r.scene.circle_S).reshape(res.depth_true.shape)
    wall = (res.surface == SURF_WALL) & (res.mask == 0)
    assume(wall.sum() >= 20)  # (looking out of the exit portal shows no wall)
    err = np.abs(res.depth_true[wall] - z_cyl[wall])
    assert np.median(err) < 2e-3  # joints (8 mm grooves) are the only displacement here
    # And nothing but wall, water and the far portal can be hit from inside.
    assert set(np.unique(res.surface)) <= {0, 1, 2, 3}
