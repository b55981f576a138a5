"""The motion guard in front of every real base: what it commands, and what it refuses."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.mission.hardware import FlagDevice, HardwareFault, MoveResult
from culvert_vision.robots.guard import GuardConfig, GuardedBase
from culvert_vision.robots.safety import STEP_SLACK_M


class ScriptedBase(FlagDevice):
    """A base that goes where it is told, losing ``lag`` of every step (a slipping foot)."""

    def __init__(self, x0: float = 0.0, lag: float = 0.0, battery: float | None = None) -> None:
        super().__init__()
        self.x = x0
        self.lag = lag
        self.battery = battery
        self.calls: list[tuple[str, float]] = []

    def move_to(self, x_m: float) -> MoveResult:
        self.calls.append(("move", x_m))
        step = x_m - self.x
        self.x += step - math.copysign(min(self.lag, abs(step)), step)
        return MoveResult(self.x, abs(step) / 0.3)

    def pose_x(self) -> float:
        return self.x

    def stop(self) -> None:
        self.calls.append(("stop", self.x))

    def battery_percent(self) -> float | None:
        return self.battery


lengths = st.floats(1.0, 120.0)
positions = st.floats(-5.0, 130.0)


@settings(max_examples=200, deadline=None)
@given(length=lengths, x0=st.floats(0.0, 1.0), target=positions, step=st.floats(0.2, 10.0))
def test_every_commanded_target_is_in_the_culvert_and_no_step_is_too_long(
    length: float, x0: float, target: float, step: float
) -> None:
    inner = ScriptedBase(x0 * length)
    guard = GuardedBase(inner, GuardConfig(length, max_step_m=step))
    res = guard.move_to(target)
    moves = [x for kind, x in inner.calls if kind == "move"]
    assert all(0.0 <= x <= length for x in moves)
    starts = [x0 * length, *moves[:-1]]
    assert all(abs(b - a) <= step + STEP_SLACK_M + 1e-9 for a, b in zip(starts, moves, strict=True))
    assert res.x_m == pytest.approx(min(max(target, 0.0), length))
    assert [b.target_m for b in guard.commanded] == moves  # what was commanded, recorded
    assert guard.commanded[-1].final and all(not b.final for b in guard.commanded[:-1])


def test_a_walk_of_two_steps_whose_first_stops_short_is_still_two_steps() -> None:
    """A legged base stops a centimetre short of its goal: the rest of a 6 m walk in 3 m steps
    (3.01 m) is one step, not a second full step and a 1 cm third."""
    inner = ScriptedBase(0.0, lag=0.01)
    guard = GuardedBase(inner, GuardConfig(10.0, max_step_m=3.0, max_slip_m=0.1))
    guard.move_to(6.0)
    assert [b.target_m for b in guard.commanded] == pytest.approx([3.0, 6.0])
    assert inner.x == pytest.approx(5.99)


@settings(max_examples=100, deadline=None)
@given(length=lengths, target=positions, lag=st.floats(0.0, 2.0), tol=st.floats(0.05, 1.0))
def test_a_lagging_base_is_stopped_exactly_when_it_lags_more_than_the_tolerance(
    length: float, target: float, lag: float, tol: float
) -> None:
    inner = ScriptedBase(0.0, lag=lag)
    guard = GuardedBase(inner, GuardConfig(length, max_step_m=None, max_slip_m=tol))
    step = min(max(target, 0.0), length)
    if min(lag, step) > tol + 1e-9:
        with pytest.raises(HardwareFault, match="stuck foot") as exc:
            guard.move_to(target)
        assert exc.value.device == "base" and "--resume" in str(exc.value)
        assert inner.calls[-1][0] == "stop"  # the robot's last command is a stop
    elif min(lag, step) < tol - 1e-9:
        guard.move_to(target)
        assert all(kind == "move" for kind, _ in inner.calls)


def test_battery_and_life_cycle_pass_through() -> None:
    inner = ScriptedBase(battery=42.0)
    guard = GuardedBase(inner, GuardConfig(10.0))
    guard.connect()
    assert guard.is_connected and inner.is_connected
    assert guard.battery_percent() == 42.0 and guard.preflight() == []
    guard.disconnect()
    assert not inner.is_connected
    with pytest.raises(ValueError, match="positive"):
        GuardConfig(float("nan"))
