"""Motion bounds and field-safety checks for real robot bases, as pure functions.

Nothing here talks to a robot, a file or a clock: each function takes numbers and returns what
was actually commanded (or whether a check passed, with the why), so that backends, the
mission controller and their tests share one definition of "safe". Units are SI (metres,
seconds, percent of battery); positions are axial positions ``x`` in the culvert frame S
(metres from the mission's origin along +x_S).

* :func:`clamp_axial_target` / :func:`bound_axial_move`: never beyond [0, culvert length], no
  single move longer than the profile's maximum step.
* :func:`expected_progress_m` / :func:`check_progress`: slip (a stuck foot, a slide) is odometry
  that disagrees with the commanded motion by more than a tolerance.
* :func:`check_axis_hold`: the body stays near the culvert axis (lateral offset, heading).
* :func:`check_battery`: the battery is above a threshold (pre-flight, return-to-portal), as
  a :class:`~culvert_vision.core.ports.CheckResult`.
* :func:`move_timeout_s`: how long a move may take before it counts as stalled.
* :func:`check_odometry_continuity`: odometry that jumps (back to its origin when the driver
  restarts, or its stamps going back) further than the robot can move between two samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from culvert_vision.core.ports import CheckResult

__all__ = [
    "STEP_SLACK_M",
    "AxialMoveBound",
    "AxisHoldCheck",
    "OdometryContinuity",
    "ProgressCheck",
    "bound_axial_move",
    "check_axis_hold",
    "check_battery",
    "check_odometry_continuity",
    "check_progress",
    "clamp_axial_target",
    "expected_progress_m",
    "move_timeout_s",
]


#: A step at most this much over the maximum is taken as one step. A legged base stops within
#: a centimetre or two of its goal, so after one full step the rest of a long walk is a full step
#: plus that stop error: split, it would cost a whole gait start and stop for a few centimetres.
STEP_SLACK_M = 0.02


def _finite(name: str, v: float) -> float:
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


def _positive(name: str, v: float) -> float:
    f = _finite(name, v)
    if f <= 0.0:
        raise ValueError(f"{name} must be > 0, got {v!r}")
    return f


def _non_negative(name: str, v: float) -> float:
    f = _finite(name, v)
    if f < 0.0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
    return f


def clamp_axial_target(x_m: float, length_m: float) -> float:
    """``x_m`` clamped into [0, ``length_m``] (the culvert between its portals)."""
    x = _finite("target x_m", x_m)
    length = _non_negative("culvert length_m", length_m)
    return min(max(x, 0.0), length)


@dataclass(frozen=True)
class AxialMoveBound:
    """What one axial move was asked for and what may actually be commanded.

    ``target_m`` lies in [0, length] and within ``max_step_m`` of ``from_m``; ``reasons`` names
    each bound that changed the request ('culvert' and/or 'max_step'); ``final`` is whether the
    commanded target is the (culvert-clamped) request, i.e. no further step is needed.
    """

    from_m: float
    requested_m: float
    target_m: float
    reasons: tuple[str, ...]
    final: bool

    @property
    def step_m(self) -> float:
        """Signed commanded displacement (m)."""
        return self.target_m - self.from_m

    @property
    def clamped(self) -> bool:
        return bool(self.reasons)


def bound_axial_move(
    from_m: float, requested_m: float, length_m: float, max_step_m: float
) -> AxialMoveBound:
    """Bound a move from ``from_m`` towards ``requested_m``.

    The target is first clamped into [0, ``length_m``]; then, if it is farther than
    ``max_step_m`` from ``from_m``, the step is shortened to ``max_step_m`` in the same
    direction (a long walk is a sequence of bounded steps, each checked before the next; a
    request within ``STEP_SLACK_M`` of the maximum step is taken as one step). A robot that
    starts outside the culvert (odometry drift at a portal) may still step back in.
    """
    x0 = _finite("current x_m", from_m)
    req = _finite("target x_m", requested_m)
    step_max = _positive("max_step_m", max_step_m)
    x_in = clamp_axial_target(req, length_m)
    reasons: list[str] = []
    if x_in != req:
        reasons.append("culvert")
    target = x_in
    final = True
    if abs(x_in - x0) > step_max + STEP_SLACK_M:
        target = x0 + math.copysign(step_max, x_in - x0)
        reasons.append("max_step")
        final = False
    return AxialMoveBound(x0, req, float(target), tuple(reasons), final)


def expected_progress_m(
    commanded_m: float, elapsed_s: float, speed_m_s: float, start_delay_s: float = 0.0
) -> float:
    """Where a base commanded to move ``commanded_m`` (signed) at ``speed_m_s`` should be,
    ``elapsed_s`` after the command, if it starts moving after ``start_delay_s`` (the gait's
    start-up). Never beyond the commanded displacement."""
    d = _finite("commanded_m", commanded_m)
    t = _non_negative("elapsed_s", elapsed_s)
    v = _positive("speed_m_s", speed_m_s)
    delay = _non_negative("start_delay_s", start_delay_s)
    return math.copysign(min(abs(d), v * max(0.0, t - delay)), d) if d else 0.0


@dataclass(frozen=True)
class ProgressCheck:
    """Odometry against the commanded motion. ``lag_m`` > 0: odometry is behind the command
    (a stuck foot, a slip in mud); ``overshoot_m`` > 0: it went farther than commanded (a
    slide). ``ok`` is whether both are within the tolerance."""

    expected_m: float
    measured_m: float
    lag_m: float
    overshoot_m: float
    tolerance_m: float

    @property
    def ok(self) -> bool:
        return self.lag_m <= self.tolerance_m and self.overshoot_m <= self.tolerance_m

    def describe(self) -> str:
        if self.lag_m > self.tolerance_m:
            return (
                f"odometry lags the command by {self.lag_m:.2f} m (moved {self.measured_m:+.2f} m "
                f"of an expected {self.expected_m:+.2f} m; tolerance {self.tolerance_m:.2f} m): "
                "slip or a stuck foot"
            )
        if self.overshoot_m > self.tolerance_m:
            return (
                f"odometry overshoots the command by {self.overshoot_m:.2f} m (moved "
                f"{self.measured_m:+.2f} m, commanded {self.expected_m:+.2f} m; tolerance "
                f"{self.tolerance_m:.2f} m): the body slid"
            )
        return f"odometry follows the command (moved {self.measured_m:+.2f} m)"


def check_progress(
    commanded_m: float,
    measured_m: float,
    elapsed_s: float,
    speed_m_s: float,
    tolerance_m: float,
    start_delay_s: float = 0.0,
) -> ProgressCheck:
    """Compare the displacement odometry measured (``measured_m``, signed, since the command)
    with what the command should have produced by ``elapsed_s`` (:func:`expected_progress_m`).

    Lag is measured against the expected progress along the commanded direction; overshoot
    against the full commanded displacement (a base may be ahead of the nominal profile, but
    never past its goal)."""
    d = _finite("commanded_m", commanded_m)
    m = _finite("measured_m", measured_m)
    tol = _non_negative("tolerance_m", tolerance_m)
    exp = expected_progress_m(d, elapsed_s, speed_m_s, start_delay_s)
    sign = 1.0 if d >= 0 else -1.0
    along = m * sign
    lag = max(0.0, abs(exp) - along)
    overshoot = max(0.0, along - abs(d)) if d else abs(m)
    return ProgressCheck(exp, m, lag, overshoot, tol)


@dataclass(frozen=True)
class AxisHoldCheck:
    lateral_m: float
    heading_rad: float
    max_lateral_m: float
    max_heading_rad: float

    @property
    def ok(self) -> bool:
        return (
            abs(self.lateral_m) <= self.max_lateral_m
            and abs(self.heading_rad) <= self.max_heading_rad
        )

    def describe(self) -> str:
        return (
            f"lateral offset {self.lateral_m:+.2f} m (max {self.max_lateral_m:.2f}), heading "
            f"{math.degrees(self.heading_rad):+.1f} deg "
            f"(max {math.degrees(self.max_heading_rad):.1f})"
        )


def check_axis_hold(
    lateral_m: float, heading_rad: float, max_lateral_m: float, max_heading_rad: float
) -> AxisHoldCheck:
    """Whether the body is near the culvert axis: |y_S| and |heading| (wrapped to [-pi, pi])
    within their limits (in a 1.2 m pipe a body 0.3 m off the axis touches the wall)."""
    y = _finite("lateral_m", lateral_m)
    h = math.remainder(_finite("heading_rad", heading_rad), 2.0 * math.pi)
    return AxisHoldCheck(
        y,
        h,
        _non_negative("max_lateral_m", max_lateral_m),
        _non_negative("max_heading_rad", max_heading_rad),
    )


def check_battery(percent: float | None, min_percent: float) -> CheckResult:
    """The battery is at or above ``min_percent`` (an unknown charge fails: a robot that cannot
    say how much charge it has must not walk into a culvert)."""
    lo = _finite("min_percent", min_percent)
    if percent is None or not math.isfinite(float(percent)):
        return CheckResult("battery", False, "battery charge unknown (no battery state)")
    p = float(percent)
    if p < lo:
        return CheckResult(
            "battery",
            False,
            f"battery at {p:.0f} %, below the profile's minimum {lo:.0f} %: charge it",
        )
    return CheckResult("battery", True, f"battery at {p:.0f} % (minimum {lo:.0f} %)")


def move_timeout_s(
    distance_m: float, speed_m_s: float, overhead_s: float = 2.0, factor: float = 2.0
) -> float:
    """How long a move of ``distance_m`` at ``speed_m_s`` may take before it counts as stalled:
    ``factor`` times the nominal time, plus the gait's ``overhead_s``."""
    d = abs(_finite("distance_m", distance_m))
    v = _positive("speed_m_s", speed_m_s)
    return _positive("factor", factor) * d / v + _non_negative("overhead_s", overhead_s)


@dataclass(frozen=True)
class OdometryContinuity:
    """Whether two consecutive odometry samples can be the same robot's motion."""

    ok: bool
    jump_m: float  # how far the position moved between the samples
    allowed_m: float  # how far it could have moved in their time
    dt_s: float  # the stamps' difference (negative: they went back)
    detail: str  # why not, naming the numbers ('' when ok)


def check_odometry_continuity(
    prev_xy: tuple[float, float],
    prev_t_s: float,
    xy: tuple[float, float],
    t_s: float,
    max_speed_m_s: float,
    *,
    tolerance_m: float = 0.15,
) -> OdometryContinuity:
    """Odometry positions (m, its own frame) at stamps (s): a sample further from the one
    before than ``max_speed_m_s`` times their time apart plus ``tolerance_m`` (noise, a
    correction of the filter), or stamped before it, is not motion: a driver restart (its
    odometry starts again at its origin), a clock reset, or another robot's odometry."""
    x0, y0 = _finite("previous x", prev_xy[0]), _finite("previous y", prev_xy[1])
    x1, y1 = _finite("x", xy[0]), _finite("y", xy[1])
    speed = _positive("max_speed_m_s", max_speed_m_s)
    tol = _non_negative("tolerance_m", tolerance_m)
    dt = _finite("t_s", t_s) - _finite("prev_t_s", prev_t_s)
    jump = math.hypot(x1 - x0, y1 - y0)
    allowed = tol + speed * max(dt, 0.0)
    if dt < 0:
        return OdometryContinuity(
            False,
            jump,
            allowed,
            dt,
            f"odometry stamps went back {-dt:.3f} s (from {prev_t_s:.3f} to {t_s:.3f} s): the "
            "driver or its clock restarted",
        )
    if jump > allowed:
        return OdometryContinuity(
            False,
            jump,
            allowed,
            dt,
            f"odometry jumped {jump:.2f} m in {dt:.3f} s, from ({x0:.2f}, {y0:.2f}) to "
            f"({x1:.2f}, {y1:.2f}) m (at most {allowed:.2f} m is motion): the driver restarted "
            "and its odometry began again at its origin",
        )
    return OdometryContinuity(True, jump, allowed, dt, "")
