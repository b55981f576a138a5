"""Frames of the rig against an independent implementation (pytransform3d) and the paper's
conventions."""

from __future__ import annotations

from functools import reduce

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pytransform3d import rotations as pr
from pytransform3d import transformations as pt

from culvert_vision.config.rig import load_rig
from culvert_vision.geometry import (
    R_OPTICAL_FROM_BODY,
    PinholeCamera,
    Ry,
    Rz,
    apply_transform,
    check_transform,
    invert_transform,
    make_transform,
)

RIG = load_rig()
angles = st.floats(-np.pi, np.pi, allow_nan=False)


@given(angles)
def test_rotations_match_pytransform3d(a: float) -> None:
    np.testing.assert_allclose(Rz(a), pr.active_matrix_from_angle(2, a), atol=1e-12)
    np.testing.assert_allclose(Ry(a), pr.active_matrix_from_angle(1, a), atol=1e-12)


def test_positive_pan_turns_left_and_positive_tilt_turns_down() -> None:
    forward = np.array([1.0, 0.0, 0.0])
    assert (Rz(0.3) @ forward)[1] > 0  # +y is left
    assert (Ry(0.3) @ forward)[2] < 0  # +z is up, so it looks down


def test_neutral_camera_axes_match_paper_extrinsics() -> None:
    # Paper III-B: +z_C = +x_S, +x_C = -y_S, +y_C = -z_S at neutral.
    for R in (RIG.T_S_C1(0.0)[:3, :3], RIG.T_S_C2(0.0, 0.0, 0.0)[:3, :3]):
        np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)
        np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)
        np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R_OPTICAL_FROM_BODY @ R_OPTICAL_FROM_BODY.T, np.eye(3), atol=1e-12)


def _chain_pt(pan: float, tilt: float, x: float) -> np.ndarray:
    """T_S_C2 chained independently with pytransform3d."""
    T_S_G = pt.transform_from(np.eye(3), [x, 0.0, 0.0])
    T_pan = pt.transform_from(pr.active_matrix_from_angle(2, pan), np.zeros(3))
    T_tilt = pt.transform_from(pr.active_matrix_from_angle(1, tilt), np.zeros(3))
    R_G_C = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]]).astype(float)
    T_G_C2 = pt.transform_from(R_G_C, np.asarray(RIG.t_G_C2))
    # pt.concat(A2B, B2C) is B2C @ A2B: chain camera -> tilt head -> pan head -> gimbal -> S.
    return reduce(pt.concat, [T_G_C2, T_tilt, T_pan, T_S_G])


@settings(max_examples=50)
@given(st.floats(-1.2, 1.2), st.floats(-0.5, 0.5), st.floats(-5.0, 70.0))
def test_T_S_C2_matches_pytransform3d(pan: float, tilt: float, x: float) -> None:
    np.testing.assert_allclose(RIG.T_S_C2(pan, tilt, x), _chain_pt(pan, tilt, x), atol=1e-12)
    np.testing.assert_allclose(
        RIG.camera2_centre_S(pan, tilt, x), _chain_pt(pan, tilt, x)[:3, 3], atol=1e-12
    )


def test_T_S_C2_is_vectorised_over_poses() -> None:
    rng = np.random.default_rng(3)
    pan, tilt, x = rng.uniform(-1, 1, 7), rng.uniform(-0.4, 0.4, 7), rng.uniform(0, 60, 7)
    T = RIG.T_S_C2(pan[:, None], tilt[:, None], x[:, None])
    assert T.shape == (7, 1, 4, 4)
    for i in range(7):
        np.testing.assert_allclose(T[i, 0], _chain_pt(pan[i], tilt[i], x[i]), atol=1e-12)


def test_invert_and_apply_match_pytransform3d() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        T = pt.random_transform(rng)
        p = rng.normal(size=(5, 3))
        np.testing.assert_allclose(invert_transform(T), pt.invert_transform(T), atol=1e-10)
        expect = pt.transform(T, pt.vectors_to_points(p))[:, :3]
        np.testing.assert_allclose(apply_transform(T, p), expect, atol=1e-10)
    Ts = np.stack([pt.random_transform(rng) for _ in range(4)])
    p = rng.normal(size=(6, 3))
    out = apply_transform(Ts, p)
    assert out.shape == (4, 6, 3)
    np.testing.assert_allclose(out[2], apply_transform(Ts[2], p))


def test_check_transform_names_the_shape() -> None:
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        check_transform(np.eye(3))
    bad = make_transform(np.eye(3) * 2, np.zeros(3))
    with pytest.raises(ValueError, match="non-orthonormal"):
        check_transform(bad)


CAM = PinholeCamera(1280, 720, 528.0, 528.0, 640.0, 360.0)


@given(st.floats(0, 1280), st.floats(0, 720), st.floats(0.05, 50.0, allow_nan=False))
def test_project_backproject_round_trip(u: float, v: float, z: float) -> None:
    p = CAM.backproject(np.array([[u, v]]), np.array([z]))
    uv, depth = CAM.project(p)
    np.testing.assert_allclose(uv, [[u, v]], atol=1e-6)
    np.testing.assert_allclose(depth, [z], rtol=1e-12)


def test_points_behind_the_camera_do_not_project() -> None:
    uv, _ = CAM.project(np.array([[0.1, 0.0, -1.0], [0.0, 0.0, 0.0]]))
    assert np.all(np.isnan(uv))
    assert not CAM.in_image(uv).any()


def test_camera1_sees_forward_along_the_culvert() -> None:
    # A point 5 m ahead on the camera's axis projects to the principal point.
    T_C1_S = invert_transform(RIG.T_S_C1(2.0))
    ahead = np.asarray(RIG.t_G_C1) + np.array([7.0, 0.0, 0.0])
    uv, z = RIG.camera1.project(apply_transform(T_C1_S, ahead))
    np.testing.assert_allclose(uv, [RIG.camera1.cx, RIG.camera1.cy], atol=1e-9)
    assert z == pytest.approx(5.0)
    # A point to the left (+y) appears left in the image (u < cx), one above appears higher.
    uv_left, _ = RIG.camera1.project(apply_transform(T_C1_S, ahead + np.array([0, 0.5, 0])))
    uv_up, _ = RIG.camera1.project(apply_transform(T_C1_S, ahead + np.array([0, 0, 0.5])))
    assert uv_left[0] < RIG.camera1.cx and uv_up[1] < RIG.camera1.cy


def test_pan_tilt_clamp_returns_what_was_commanded() -> None:
    assert RIG.clamp_pan_tilt(2.0, -1.0) == (RIG.pan_limits_rad[1], RIG.tilt_limits_rad[0])
    assert RIG.clamp_pan_tilt(0.1, 0.2) == (0.1, 0.2)
