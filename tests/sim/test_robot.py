"""The simulated robot: clamps, clock, odometry and deterministic captures."""

from __future__ import annotations

import numpy as np
import pytest

from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.sim import Scene, make_sim_robot


def test_pan_tilt_clamps_and_reports_what_it_commanded(smoke: Scene, small_rig: Rig) -> None:
    robot = make_sim_robot(smoke, small_rig, seed=0)
    robot.connect()
    cmd = robot.pan_tilt.command(np.deg2rad(90.0), np.deg2rad(-40.0))
    assert cmd.clamped
    assert cmd.pan_rad == pytest.approx(small_rig.pan_limits_rad[1])
    assert cmd.tilt_rad == pytest.approx(small_rig.tilt_limits_rad[0])
    assert robot.pan_tilt.read() == (cmd.pan_rad, cmd.tilt_rad)
    # The slew takes the larger swing at the rig's rate (plus a short mechanical settle).
    assert cmd.duration_s >= small_rig.pan_limits_rad[1] / small_rig.slew_rad_s
    inside = robot.pan_tilt.command(0.1, 0.05)
    assert not inside.clamped


def test_clock_advances_by_moves_slews_and_captures(smoke: Scene, small_rig: Rig) -> None:
    robot = make_sim_robot(smoke, small_rig, seed=0)
    robot.connect()
    t0 = robot.clock.now()
    res = robot.base.move_to(3.0)
    assert res.duration_s >= 3.0 / small_rig.base_speed_m_s
    assert robot.clock.now() - t0 == pytest.approx(res.duration_s)
    t1 = robot.clock.now()
    robot.pan_tilt.command(0.5, 0.0)
    t2 = robot.clock.now()
    assert t2 > t1
    robot.lights.set_flood(True)
    f = robot.camera1.capture()
    assert robot.clock.now() > t2 and f.stamp_s == robot.clock.now()
    robot.clock.sleep(small_rig.settle_s)
    assert robot.clock.now() == pytest.approx(f.stamp_s + small_rig.settle_s)
    assert abs(robot.base.pose_x() - 3.0) < 0.05


def test_base_refuses_targets_outside_the_culvert(smoke: Scene, small_rig: Rig) -> None:
    robot = make_sim_robot(smoke, small_rig, seed=0)
    robot.connect()
    with pytest.raises(HardwareFault, match="outside the culvert"):
        robot.base.move_to(smoke.length_m + 5)


def test_unconnected_device_and_injected_faults(smoke: Scene, small_rig: Rig) -> None:
    robot = make_sim_robot(smoke, small_rig, seed=0, fault_on_call={"camera2": 2})
    with pytest.raises(HardwareFault, match="not connected"):
        robot.base.move_to(1.0)
    robot.connect()
    robot.camera2.capture()
    with pytest.raises(HardwareFault) as e:
        robot.camera2.capture()
    assert e.value.device == "camera2"
    with pytest.raises(ValueError, match="allowed options"):
        make_sim_robot(smoke, small_rig, bogus=1)


def test_captures_are_deterministic_for_seed_and_pose(smoke: Scene, small_rig: Rig) -> None:
    def shoot(seed: int, detour: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        robot = make_sim_robot(smoke, small_rig, seed=seed)
        robot.connect()
        robot.lights.set_flood(True)
        if detour:  # a different history (e.g. a resumed mission) must not change the capture
            robot.base.move_to(7.0)
            robot.pan_tilt.command(-0.3, 0.1)
        robot.base.move_to(2.0)
        robot.pan_tilt.command(0.4, 0.1)
        f1 = robot.camera1.capture()
        robot.lights.set_inspection(True)
        f2 = robot.camera2.capture()
        assert f1.depth is not None
        return f1.rgb, np.nan_to_num(f1.depth, nan=-1), f2.rgb

    a, b, c = shoot(3, False), shoot(3, True), shoot(4, False)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_lights_off_gives_a_dark_frame(smoke: Scene, small_rig: Rig) -> None:
    robot = make_sim_robot(smoke, small_rig, seed=0)
    robot.connect()
    robot.base.move_to(5.0)
    dark = robot.camera1.capture()
    robot.lights.set_flood(True)
    lit = robot.camera1.capture()
    assert dark.rgb.mean() < 0.25 * lit.rgb.mean()


def test_odometry_drift_is_a_function_of_position(smoke: Scene, small_rig: Rig) -> None:
    a = make_sim_robot(smoke, small_rig, seed=2, odometry_drift_per_m=0.02)
    b = make_sim_robot(smoke, small_rig, seed=2, odometry_drift_per_m=0.02)
    a.connect()
    b.connect()
    a.base.move_to(8.0)
    a.base.move_to(4.0)
    b.base.move_to(4.0)
    assert a.base.pose_x() == b.base.pose_x()  # odometry: where it thinks it is
    assert a.base.true_x == b.base.true_x != a.base.pose_x()  # the world: drifted, same
    f = b.camera1.capture()
    assert f.x_m == b.base.pose_x() and f.truth["x_true_m"] == pytest.approx(b.base.true_x)
    np.testing.assert_allclose(f.T_S_C1, small_rig.T_S_C1(f.x_m))
