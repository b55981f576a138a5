"""Message conversions: bit-exact images, nanosecond times, clear errors for bad input."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st


@pytest.mark.parametrize(
    ("encoding", "dtype", "shape"),
    [
        ("rgb8", np.uint8, (5, 7, 3)),
        ("mono8", np.uint8, (5, 7)),
        ("16SC1", np.int16, (4, 6)),
        ("mono16", np.uint16, (4, 6)),
        ("32FC1", np.float32, (3, 9)),
    ],
)
def test_images_round_trip_bit_exact(encoding: str, dtype: type, shape: tuple[int, ...]) -> None:
    from culvert_vision.ros2.convert import image_array, image_msg, to_time

    rng = np.random.default_rng(7)
    a = (rng.standard_normal(shape) * 1000).astype(dtype)
    msg = image_msg(a, encoding, to_time(2.0), "cam")
    assert msg.step == shape[1] * a.itemsize * (shape[2] if len(shape) == 3 else 1)
    b = image_array(msg)
    assert b.dtype == a.dtype and b.shape == a.shape
    np.testing.assert_array_equal(a, b)


def test_padded_rows_and_bad_images_are_handled() -> None:
    from culvert_vision.ros2.convert import image_array, image_msg, to_time

    a = np.arange(12, dtype=np.uint8).reshape(3, 4)
    msg = image_msg(a, "mono8", to_time(0.0), "cam")
    msg.step = 6  # a driver that pads each row to 6 bytes
    msg.data = b"".join(bytes(r) + b"\xff\xff" for r in a)
    np.testing.assert_array_equal(image_array(msg), a)
    with pytest.raises(ValueError, match=r"rgb8 needs a uint8 array of shape \(H, W, 3\)"):
        image_msg(np.zeros((3, 4), np.uint8), "rgb8", to_time(0.0), "cam")
    with pytest.raises(ValueError, match="unsupported encoding"):
        image_msg(a, "yuv422", to_time(0.0), "cam")
    msg.data = b"\x00" * 5
    with pytest.raises(ValueError, match="too short"):
        image_array(msg)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=0.0, max_value=1e6, allow_nan=False))
def test_times_keep_the_nanosecond(t: float) -> None:
    from culvert_vision.ros2.convert import from_time, time_key, to_time

    m = to_time(t)
    assert 0 <= m.nanosec < 1_000_000_000
    assert time_key(m) == round(t * 1e9)
    assert abs(from_time(m) - t) <= 1e-9 + 1e-15 * t


def test_bad_times_and_joints_are_refused() -> None:
    from culvert_vision.ros2.convert import (
        joint_state_msg,
        pan_tilt_from_joint_state,
        pan_tilt_from_trajectory,
        to_time,
        trajectory_msg,
    )

    with pytest.raises(ValueError, match="finite"):
        to_time(math.nan)
    with pytest.raises(ValueError, match=">= 0"):
        to_time(-1.0)
    js = joint_state_msg(("pan", "tilt"), 0.1, -0.2, to_time(1.0))
    assert pan_tilt_from_joint_state(js, ("pan", "tilt")) == (0.1, -0.2)
    with pytest.raises(ValueError, match="lacks"):
        pan_tilt_from_joint_state(js, ("yaw", "tilt"))
    tr = trajectory_msg(("pan", "tilt"), 0.3, 0.4, 1.25, to_time(1.0))
    assert pan_tilt_from_trajectory(tr, ("pan", "tilt")) == (0.3, 0.4)
    assert (tr.points[0].time_from_start.sec, tr.points[0].time_from_start.nanosec) == (
        1,
        250_000_000,
    )
    tr.points = []
    with pytest.raises(ValueError, match="no points"):
        pan_tilt_from_trajectory(tr, ("pan", "tilt"))


def test_camera_info_and_truth_round_trip() -> None:
    from culvert_vision.config.rig import load_rig
    from culvert_vision.ros2.convert import (
        camera_from_info,
        camera_info_msg,
        to_time,
        truth_from_json,
        truth_json,
    )

    cam = load_rig().camera1
    info = camera_info_msg(cam, to_time(3.0), "cam")
    assert camera_from_info(info) == cam
    info.d = [0.1, 0, 0, 0, 0]
    with pytest.raises(ValueError, match="rectified"):
        camera_from_info(info)
    mask = np.random.default_rng(0).integers(-1, 5, (6, 8)).astype(np.int16)
    truth = {"defect_mask": mask, "defect_ids": ["D01"], "lights": {"flood": True, "level": 0.5}}
    stamp_ns, back = truth_from_json(truth_json(truth, to_time(3.5)))
    assert stamp_ns == 3_500_000_000
    np.testing.assert_array_equal(back["defect_mask"], mask)
    assert back["defect_mask"].dtype == np.int16
    assert back["defect_ids"] == ["D01"] and back["lights"] == {"flood": True, "level": 0.5}


def test_interface_build_is_current_and_keyed_by_the_sources(tmp_path: Any) -> None:
    """The installed interfaces carry the digest of the files they were built from; a change
    to any interface file changes it (and so triggers a rebuild)."""
    import shutil

    from culvert_vision.ros2 import build_interfaces as bi

    bi.ensure()
    assert bi.is_current()
    copy = tmp_path / "interfaces"
    shutil.copytree(bi.interfaces_dir(), copy)
    assert bi.source_digest(copy) == bi.source_digest()
    (copy / "culvert_vision_interfaces" / "action" / "MoveAxial.action").write_text(
        "float64 x_m\n---\n---\n"
    )
    assert bi.source_digest(copy) != bi.source_digest()
    shutil.rmtree(copy)
    shutil.copytree(bi.interfaces_dir(), copy)
    (copy / "spot_msgs" / "action" / "Trajectory.action").write_text("---\n---\n")
    assert bi.source_digest(copy) != bi.source_digest()
    actions = bi.load_actions()
    assert {"InspectWaypoint", "VisitViewpoint", "MoveAxial"} <= set(dir(actions))
    # upstream's types under upstream's names, as the drivers have them on the wire
    fjt = bi.load_actions("control_msgs").FollowJointTrajectory
    assert fjt.Result.GOAL_TOLERANCE_VIOLATED == -5
    assert "component_goal_tolerance" in fjt.Goal.get_fields_and_field_types()
    traj = bi.load_actions("spot_msgs").Trajectory
    assert traj.Goal.get_fields_and_field_types()["target_pose"] == "geometry_msgs/PoseStamped"
    assert set(traj.Result.get_fields_and_field_types()) == {"success", "message"}
