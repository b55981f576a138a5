"""The pure parts of the vendor-driver clients: image encodings, demosaicing, depth units, the
intrinsics check, the base's planar goals, and robot profiles (no ROS graph needed)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.ros2.drivers.config import ZedConfig, join_name
from culvert_vision.ros2.drivers.images import (
    compare_intrinsics,
    demosaic,
    depth_metres,
    mosaic,
    raw_array,
    to_rgb,
)
from culvert_vision.ros2.drivers.planar import (
    Pose2,
    body_goal,
    goal_duration_s,
    to_culvert,
    wrap,
)
from culvert_vision.ros2.drivers.profile import load_driver_profile

PATTERNS = ("rggb", "bggr", "gbrg", "grbg")


def _smooth_rgb(h: int, w: int, seed: int) -> np.ndarray:
    """A smooth colour image (a Bayer sensor's band-limited scene)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    out = np.empty((h, w, 3))
    for c in range(3):
        a, b, p = rng.uniform(0.02, 0.08, 3)
        out[..., c] = 128 + 100 * np.sin(a * x + p) * np.cos(b * y)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("pattern", PATTERNS)
def test_demosaic_recovers_a_smooth_image_in_every_pattern(pattern: str) -> None:
    rgb = _smooth_rgb(48, 64, seed=PATTERNS.index(pattern))
    raw = mosaic(rgb, pattern)
    back = to_rgb(raw, f"bayer_{pattern}8")
    assert back.shape == rgb.shape and back.dtype == np.uint8
    inner = (slice(2, -2), slice(2, -2))  # borders replicate
    err = np.abs(back[inner].astype(int) - rgb[inner].astype(int))
    assert err.mean() < 3.0 and err.max() < 25
    # the sampled channel of every pixel is kept exactly
    for i, c in enumerate(pattern):
        k = "rgb".index(c)
        np.testing.assert_array_equal(
            back[i // 2 :: 2, i % 2 :: 2, k], rgb[i // 2 :: 2, i % 2 :: 2, k]
        )
    # a wrong pattern gives visibly wrong colours (the pattern matters)
    wrong = to_rgb(raw, f"bayer_{PATTERNS[(PATTERNS.index(pattern) + 1) % 4]}8")
    assert np.abs(wrong[inner].astype(int) - rgb[inner].astype(int)).mean() > 3 * err.mean()


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 9), st.integers(2, 9), st.integers(0, 255), st.sampled_from(PATTERNS))
def test_demosaic_of_a_flat_field_is_flat(h: int, w: int, v: int, pattern: str) -> None:
    raw = np.full((h, w), v, np.uint8)
    np.testing.assert_array_equal(demosaic(raw, pattern), np.full((h, w, 3), v, np.uint8))


def test_colour_encodings_of_the_drivers() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    bgra = np.concatenate([rgb[..., ::-1], np.full((5, 7, 1), 255, np.uint8)], axis=2)
    np.testing.assert_array_equal(to_rgb(bgra, "bgra8"), rgb)  # the ZED's default
    np.testing.assert_array_equal(to_rgb(rgb[..., ::-1], "bgr8"), rgb)
    np.testing.assert_array_equal(to_rgb(rgb, "rgb8"), rgb)
    # padded rows (step > width * 4) as image_transport may send them
    padded = np.zeros((5, 7 * 4 + 4), np.uint8)
    padded[:, : 7 * 4] = bgra.reshape(5, -1)
    a = raw_array(padded.tobytes(), 7, 5, 7 * 4 + 4, "bgra8")
    np.testing.assert_array_equal(to_rgb(a, "bgra8"), rgb)
    with pytest.raises(ValueError, match="too short"):
        raw_array(b"\0" * 10, 7, 5, 28, "bgra8")
    with pytest.raises(ValueError, match="unsupported image encoding 'yuv422'"):
        raw_array(b"", 1, 1, 2, "yuv422")


def test_depth_in_metres_from_both_zed_encodings() -> None:
    m = np.array([[1.5, np.nan], [np.inf, -np.inf]], np.float32)
    d = depth_metres(m, "32FC1")
    assert d[0, 0] == np.float32(1.5) and np.isnan(d[0, 1]) and np.isnan(d[1]).all()
    mm = np.array([[1500, 0], [65535, 300]], np.uint16)  # openni_depth_mode
    d = depth_metres(mm, "16UC1")
    assert d.dtype == np.float32
    np.testing.assert_allclose(d[[0, 1, 1], [0, 0, 1]], [1.5, 65.535, 0.3], rtol=1e-6)
    assert np.isnan(d[0, 1])
    with pytest.raises(ValueError, match="not a depth encoding"):
        depth_metres(mm, "mono16")


def test_intrinsics_check_scales_the_rig_and_flags_over_one_percent() -> None:
    rig = PinholeCamera(2208, 1242, 1060.0, 1060.0, 1104.0, 621.0)
    half = PinholeCamera(1104, 621, 530.0, 530.0, 552.0, 310.5)  # the same camera, HD1080 -> half
    assert not compare_intrinsics(half, rig).disagrees(0.01)
    off = PinholeCamera(1104, 621, 530.0 * 1.02, 530.0, 552.0, 310.5)
    chk = compare_intrinsics(off, rig)
    assert chk.disagrees(0.01) and not chk.disagrees(0.03)
    assert "fx" in chk.message and "2.0 %" in chk.message


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-20, 20),
    st.floats(-20, 20),
    st.floats(-math.pi, math.pi),
    st.floats(-5, 5),
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.floats(-10, 30),
)
def test_body_goal_lands_on_the_axis(
    ax: float, ay: float, ayaw: float, x: float, y: float, yaw: float, target: float
) -> None:
    """From any pose, the body-frame goal composed onto the odom pose reaches the culvert axis
    at the target, heading along it (the correction of drift and heading)."""
    anchor = Pose2(ax, ay, ayaw)
    # the robot's odom pose, given in the culvert frame as (x, y, yaw)
    c, s = math.cos(ayaw), math.sin(ayaw)
    odom = Pose2(ax + c * x - s * y, ay + s * x + c * y, wrap(ayaw + yaw))
    cur = to_culvert(odom, anchor, 0.0)
    assert cur.x == pytest.approx(x, abs=1e-9) and cur.y == pytest.approx(y, abs=1e-9)
    g = body_goal(cur, target)
    co, so = math.cos(odom.yaw), math.sin(odom.yaw)
    end = Pose2(odom.x + co * g.x - so * g.y, odom.y + so * g.x + co * g.y, odom.yaw + g.yaw)
    e = to_culvert(end, anchor, 0.0)
    assert e.x == pytest.approx(target, abs=1e-7)
    assert e.y == pytest.approx(0.0, abs=1e-7)
    assert math.sin(e.yaw) == pytest.approx(0.0, abs=1e-9) and math.cos(e.yaw) > 0


def test_goal_duration_is_whole_seconds_bounded_by_distance_and_speed() -> None:
    assert goal_duration_s(Pose2(3.0, 0.0, 0.0), 0.3, 0.5, 3.0) == 13  # 10 s walk + margin
    assert goal_duration_s(Pose2(0.0, 0.0, 1.0), 0.3, 0.5, 0.0) == 2  # the turn dominates
    assert goal_duration_s(Pose2(0.0, 0.0, 0.0), 0.3, 0.5, 0.0) == 1  # never 0 (aborted)


def test_shipped_profile_has_the_drivers_default_names() -> None:
    p = load_driver_profile("spot-ros2-zed-flir")
    d = {k: e.config for k, e in p.devices.items()}
    assert set(d) == {"base", "pan_tilt", "camera1", "camera2"}  # lights: none
    assert d["camera1"].topic("image") == "/zed/zed_node/rgb/color/rect/image"
    assert d["camera1"].topic("depth") == "/zed/zed_node/depth/depth_registered"
    assert d["camera2"].topic("image") == "/flir_camera/image_raw"
    assert d["pan_tilt"].action == "/gimbal_trajectory_controller/follow_joint_trajectory"
    assert d["pan_tilt"].joints == ("gimbal_pan_joint", "gimbal_tilt_joint")
    assert (
        d["base"].name("trajectory") == "/trajectory" and d["base"].name("odometry") == "/odometry"
    )
    assert "/zed/zed_node/rgb/color/rect/image" in p.topics() and "/odometry" in p.topics()
    assert p.source.startswith("#")  # its text, for the run folder
    # older wrappers by one option; a spot_name puts everything under it
    assert ZedConfig(names="4.x").topic("image") == "/zed/zed_node/rgb/image_rect_color"
    assert join_name("spot1", "trajectory") == "/spot1/trajectory"
    assert join_name("", "/abs/x") == "/abs/x"


def test_profile_mistakes_name_the_key(tmp_path: Path) -> None:
    from culvert_vision.errors import ConfigError

    base = yaml.safe_load(load_driver_profile("spot-ros2-zed-flir").source)

    def load(**devices: object) -> None:
        p = tmp_path / "p.yaml"
        p.write_text(yaml.safe_dump(dict(base, devices=dict(base["devices"], **devices))))
        load_driver_profile(p)

    with pytest.raises(ConfigError, match=r"camera1.*unknown option\(s\) \['nod'\]"):
        load(camera1={"backend": "zed-ros2", "nod": "/x"})
    with pytest.raises(ConfigError, match="trigger must be software or none"):
        load(camera2={"backend": "spinnaker-ros2", "trigger": "hardware"})
    with pytest.raises(ConfigError, match="stall_s must be a number"):
        load(base={"backend": "spot-ros2", "stall_s": "4"})
    with pytest.raises(ConfigError, match="no device uses a ROS 2 driver backend"):
        load_driver_profile("sim")
    with pytest.raises(ConfigError, match="no robot profile 'nope'"):
        load_driver_profile("nope")


def test_the_profiles_graph_block_sets_the_discovery_timeouts(tmp_path: Path) -> None:
    """``graph:`` (optional) reaches the drivers' context; a mistyped key names itself."""
    from culvert_vision.app.profile import load_robot_profile
    from culvert_vision.errors import ConfigError
    from culvert_vision.ros2.drivers import provide_driver_context
    from culvert_vision.ros2.drivers.config import GraphConfig

    base = yaml.safe_load(load_driver_profile("spot-ros2-zed-flir").source)
    assert load_driver_profile("spot-ros2-zed-flir").graph == GraphConfig()
    p = tmp_path / "p.yaml"
    p.write_text(
        yaml.safe_dump(dict(base, graph={"discovery_timeout_s": 6, "match_settle_s": 0.2}))
    )
    assert load_driver_profile(p).graph == GraphConfig(discovery_timeout_s=6.0, match_settle_s=0.2)
    rp = load_robot_profile(p)
    assert rp.graph == {"discovery_timeout_s": 6, "match_settle_s": 0.2}
    # what the driver clients wait with (provide_driver_context reads the app's profile)
    pytest.importorskip("rclpy", reason="the drivers' context needs the [ros2] extra")
    provided: dict[str, Any] = {}

    class Ctx:
        profile = rp

        def provide(self, key: str, value: object) -> None:
            provided[key] = value

    dctx = provide_driver_context(Ctx(), None, sim_time=False)
    assert (dctx.discovery_timeout_s, dctx.match_settle_s, dctx.clock.timeout_s) == (6, 0.2, 6)
    assert list(provided.values()) == [dctx]
    p.write_text(yaml.safe_dump(dict(base, graph={"discovery_timeout": 6})))
    with pytest.raises(ConfigError, match=r"graph.*unknown option\(s\) \['discovery_timeout'\]"):
        load_driver_profile(p)
    p.write_text(yaml.safe_dump(dict(base, graph={"discovery_timeout_s": 0})))
    with pytest.raises(ConfigError, match="discovery_timeout_s must be > 0"):
        load_driver_profile(p)
