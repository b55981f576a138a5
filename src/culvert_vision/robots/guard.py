"""The motion guard every non-simulated base goes through: an :class:`AxialBase` adapter that
applies the pure bounds of :mod:`culvert_vision.robots.safety` to whatever base is configured
(Spot's SDK, ``spot_ros2``, a custom driver), so no backend can forget them.

* A target is clamped into [0, culvert length]; a long walk is split into steps no longer than
  the profile's ``max_step_m``, each checked before the next.
* After each step, odometry is compared with the step commanded: a disagreement beyond
  ``max_slip_m`` (a stuck foot, a slip in mud, a slide) stops the robot and raises
  :class:`HardwareFault`, so the waypoint ends as a fault, the robot safe, the run resumable.
* :attr:`GuardedBase.commanded` keeps every bound applied: what was asked and what was actually
  commanded, for the journal and the tests.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

from culvert_vision.core.ports import CheckResult
from culvert_vision.mission.hardware import (
    AxialBase,
    BatteryReporting,
    HardwareFault,
    MoveResult,
    ReportsTeardown,
)
from culvert_vision.robots.safety import AxialMoveBound, bound_axial_move, check_progress


@dataclass(frozen=True)
class GuardConfig:
    """The bounds of one mission: the culvert's length, and the profile's safety section
    (None: that bound is not applied)."""

    length_m: float
    max_step_m: float | None = None
    max_slip_m: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.length_m) and self.length_m > 0):
            raise ValueError(
                f"culvert length must be a positive number of metres, got {self.length_m}"
            )


class GuardedBase:
    """``inner`` with the motion bounds applied to every move (see the module docstring).
    Life cycle and everything else pass through to ``inner``."""

    def __init__(self, inner: AxialBase, config: GuardConfig) -> None:
        self.inner = inner
        self.config = config
        self.commanded: list[AxialMoveBound] = []

    # -- life cycle ------------------------------------------------------------------------
    def connect(self) -> None:
        self.inner.connect()

    def disconnect(self) -> None:
        self.inner.disconnect()

    @property
    def is_connected(self) -> bool:
        return self.inner.is_connected

    def teardown_failures(self) -> list[str]:
        return self.inner.teardown_failures() if isinstance(self.inner, ReportsTeardown) else []

    def preflight(self) -> list[CheckResult]:
        check = getattr(self.inner, "preflight", None)
        return list(check()) if check is not None else []

    # -- the base --------------------------------------------------------------------------
    def pose_x(self) -> float:
        return self.inner.pose_x()

    def stop(self) -> None:
        self.inner.stop()

    def battery_percent(self) -> float | None:
        return self.inner.battery_percent() if isinstance(self.inner, BatteryReporting) else None

    def move_to(self, x_m: float) -> MoveResult:
        """Walk towards ``x_m`` in bounded, checked steps; returns the last odometry."""
        cfg = self.config
        x = self.inner.pose_x()
        # No bound on the step: one step to the clamped target.
        max_step = cfg.max_step_m if cfg.max_step_m is not None else cfg.length_m + abs(x) + 1.0
        n_max = math.ceil((cfg.length_m + abs(x)) / max_step) + 2
        total_s = 0.0
        for _ in range(n_max):
            bound = bound_axial_move(x, x_m, cfg.length_m, max_step)
            self.commanded.append(bound)
            res = self.inner.move_to(bound.target_m)
            total_s += res.duration_s
            self._check_slip(bound, res.x_m)
            x = res.x_m
            if bound.final:
                return MoveResult(x_m=x, duration_s=total_s)
        self._stop_quietly()
        raise HardwareFault(
            "base", f"could not reach x = {x_m:.2f} m in {n_max} bounded steps (at {x:.2f} m)"
        )

    def _check_slip(self, bound: AxialMoveBound, x_after: float) -> None:
        tol = self.config.max_slip_m
        if tol is None:
            return
        step = bound.step_m
        # The move has finished: the whole commanded step is what odometry should show.
        chk = check_progress(step, x_after - bound.from_m, abs(step) + 1.0, 1.0, tol)
        if not chk.ok:
            self._stop_quietly()
            raise HardwareFault(
                "base",
                f"{chk.describe()} between x = {bound.from_m:.2f} and {bound.target_m:.2f} m; "
                "the robot is stopped: check it, then continue with --resume",
            )

    def _stop_quietly(self) -> None:
        with contextlib.suppress(Exception):  # the fault is what the caller must hear about
            self.inner.stop()
