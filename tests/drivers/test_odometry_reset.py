"""Odometry that jumps (a driver restart begins it again at its origin) is told from motion,
and the culvert frame re-anchored after it keeps the robot where it was (pure parts)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.robots.safety import check_odometry_continuity
from culvert_vision.ros2.drivers.planar import Pose2, reanchor, to_culvert


def test_walking_is_motion_a_restart_is_not() -> None:
    walk = check_odometry_continuity((10.0, 0.0), 100.0, (10.03, 0.0), 100.1, 0.9)
    assert walk.ok and walk.detail == ""
    restart = check_odometry_continuity((10.0, 0.2), 100.0, (0.0, 0.0), 100.1, 0.9)
    assert not restart.ok and restart.jump_m == pytest.approx(math.hypot(10.0, 0.2))
    assert "odometry jumped 10.00 m" in restart.detail and "driver restarted" in restart.detail
    # a long gap (a starved link) allows what the robot could walk meanwhile
    assert check_odometry_continuity((0.0, 0.0), 0.0, (3.0, 0.0), 10.0, 0.9).ok


def test_stamps_that_go_back_are_a_restart_too() -> None:
    c = check_odometry_continuity((1.0, 0.0), 50.0, (1.0, 0.0), 2.0, 0.9)
    assert not c.ok and c.dt_s == pytest.approx(-48.0) and "stamps went back 48.000 s" in c.detail


def test_bad_numbers_are_refused() -> None:
    with pytest.raises(ValueError, match="max_speed_m_s"):
        check_odometry_continuity((0, 0), 0, (0, 0), 1, 0.0)
    with pytest.raises(ValueError, match="x must be finite"):
        check_odometry_continuity((0, 0), 0, (math.nan, 0), 1, 1.0)


coord = st.floats(-50, 50)
angle = st.floats(-math.pi, math.pi)


@settings(max_examples=60, deadline=None)
@given(coord, coord, angle, coord, coord, angle, st.floats(-5, 5))
def test_reanchor_keeps_the_culvert_pose(
    ox: float, oy: float, oyaw: float, sx: float, sy: float, syaw: float, x0: float
) -> None:
    q, p_S = Pose2(ox, oy, oyaw), Pose2(sx, sy, syaw)
    got = to_culvert(q, reanchor(q, p_S, x0), x0)
    assert got.x == pytest.approx(p_S.x, abs=1e-9) and got.y == pytest.approx(p_S.y, abs=1e-9)
    assert math.cos(got.yaw - p_S.yaw) == pytest.approx(1.0, abs=1e-9)
