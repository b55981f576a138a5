"""Property tests of the motion bounds, the slip check and the planar culvert frame."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.robots.safety import (
    STEP_SLACK_M,
    bound_axial_move,
    check_axis_hold,
    check_battery,
    check_progress,
    clamp_axial_target,
    expected_progress_m,
    move_timeout_s,
)
from culvert_vision.robots.spot_sdk.frames import (
    SE2,
    anchor_from_body,
    axis_goal_in_odom,
    body_in_culvert,
)

x = st.floats(-500, 500, allow_nan=False)
length = st.floats(0.5, 300, allow_nan=False)
step = st.floats(0.05, 20, allow_nan=False)


@given(x, length)
def test_clamp_lands_in_the_culvert_and_keeps_what_is_inside(x_m: float, L: float) -> None:
    c = clamp_axial_target(x_m, L)
    assert 0.0 <= c <= L
    if 0.0 <= x_m <= L:
        assert c == x_m
    else:
        assert c in (0.0, L) and abs(c - x_m) == min(abs(x_m), abs(x_m - L))


@given(x, x, length, step)
def test_bound_never_leaves_the_culvert_nor_exceeds_the_step(
    x0: float, req: float, L: float, s: float
) -> None:
    b = bound_axial_move(x0, req, L, s)
    assert abs(b.step_m) <= s + STEP_SLACK_M + 1e-9
    inside = clamp_axial_target(req, L)
    if 0.0 <= x0 <= L:  # from inside the culvert a step never leaves it
        assert -1e-9 <= b.target_m <= L + 1e-9
    # the step always goes towards the (clamped) request, never past it
    assert abs(inside - b.target_m) <= abs(inside - x0) + 1e-9
    assert b.final == (b.target_m == inside)
    assert ("culvert" in b.reasons) == (inside != req)
    assert ("max_step" in b.reasons) == (not b.final)


@given(x, length, step)
def test_repeated_bounded_steps_reach_the_clamped_target(x0: float, L: float, s: float) -> None:
    target = 0.37 * L
    pos, n = min(max(x0, 0.0), L), 0
    while True:
        b = bound_axial_move(pos, target, L, s)
        pos, n = b.target_m, n + 1
        if b.final:
            break
        assert n < 10_000
    assert pos == pytest.approx(target)
    assert n <= math.ceil(abs(target - min(max(x0, 0.0), L)) / s) + 1


def test_bounds_reject_nonsense() -> None:
    with pytest.raises(ValueError, match="finite"):
        bound_axial_move(0.0, math.nan, 10.0, 1.0)
    with pytest.raises(ValueError, match="max_step_m"):
        bound_axial_move(0.0, 1.0, 10.0, 0.0)


speed = st.floats(0.05, 3.0)
elapsed = st.floats(0, 60)


@given(st.floats(-10, 10), elapsed, speed, st.floats(0, 2), st.floats(0.01, 1))
def test_a_base_that_follows_its_command_never_slips(
    d: float, t: float, v: float, delay: float, tol: float
) -> None:
    # exact tracking of the nominal profile, and any base ahead of it but short of the goal
    exp = expected_progress_m(d, t, v, delay)
    assert abs(exp) <= abs(d) + 1e-12 and (exp == 0 or math.copysign(1, exp) == math.copysign(1, d))
    assert check_progress(d, exp, t, v, tol, delay).ok
    assert check_progress(d, d, t, v, tol, delay).ok


@given(st.floats(0.5, 10), st.sampled_from([-1.0, 1.0]), speed, st.floats(0.05, 0.5))
def test_odometry_that_lags_or_overshoots_beyond_the_tolerance_is_slip(
    dist: float, sign: float, v: float, tol: float
) -> None:
    d = sign * dist
    t_done = dist / v + 1.0  # long after the base should have arrived
    stuck = check_progress(d, d - sign * (tol + 0.01), t_done, v, tol, 1.0)
    assert not stuck.ok and stuck.lag_m > tol and "lags" in stuck.describe()
    slid = check_progress(d, d + sign * (tol + 0.01), t_done, v, tol, 1.0)
    assert not slid.ok and slid.overshoot_m > tol and "overshoots" in slid.describe()
    wrong_way = check_progress(d, -sign * (tol + 0.01), 0.0, v, tol, 1.0)
    assert not wrong_way.ok


def test_progress_before_the_gait_starts_is_not_slip() -> None:
    assert check_progress(2.0, 0.0, 0.9, 0.5, 0.1, start_delay_s=1.0).ok
    assert not check_progress(2.0, 0.0, 2.0, 0.5, 0.1, start_delay_s=1.0).ok


@given(st.floats(-1, 1), st.floats(-10, 10))
def test_axis_hold_wraps_the_heading(y: float, h: float) -> None:
    c = check_axis_hold(y, h, 0.25, math.radians(20))
    assert -math.pi <= c.heading_rad <= math.pi
    assert c.ok == (abs(y) <= 0.25 and abs(math.remainder(h, 2 * math.pi)) <= math.radians(20))


def test_battery_check() -> None:
    assert check_battery(55.0, 30.0).ok
    low = check_battery(12.0, 30.0)
    assert not low.ok and "12 %" in low.detail and "charge" in low.detail
    assert not check_battery(None, 30.0).ok


@given(st.floats(0, 100), st.floats(0.05, 3))
def test_move_timeout_grows_with_distance(d: float, v: float) -> None:
    assert move_timeout_s(d, v) >= d / v
    assert move_timeout_s(d + 1, v) > move_timeout_s(d, v)


poses = st.builds(SE2, st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-math.pi, math.pi))


@settings(max_examples=200)
@given(poses, poses)
def test_se2_composition_and_inverse(a: SE2, b: SE2) -> None:
    ab = a * b
    back = a.inverse() * ab
    assert back.x == pytest.approx(b.x, abs=1e-6)
    assert back.y == pytest.approx(b.y, abs=1e-6)
    assert math.remainder(back.yaw - b.yaw, 2 * math.pi) == pytest.approx(0, abs=1e-9)


@given(poses, st.floats(-5, 60), st.floats(-5, 60))
def test_culvert_frame_anchored_on_the_body(
    T_odom_body: SE2, x_start: float, x_goal: float
) -> None:
    T_odom_S = anchor_from_body(T_odom_body, x_start)
    p = body_in_culvert(T_odom_S, T_odom_body)
    assert (p.x, p.y, p.yaw) == pytest.approx((x_start, 0.0, 0.0), abs=1e-6)
    # a goal on the axis is x_goal - x_start ahead of the start along the start heading
    g = axis_goal_in_odom(T_odom_S, x_goal)
    ahead = T_odom_body * SE2(x_goal - x_start, 0.0, 0.0)
    assert (g.x, g.y) == pytest.approx((ahead.x, ahead.y), abs=1e-6)
    gS = body_in_culvert(T_odom_S, g)
    assert (gS.x, gS.y, gS.yaw) == pytest.approx((x_goal, 0.0, 0.0), abs=1e-6)
