"""A simple geometric planner for runner tests: fast, predictable, and able to script an
infeasible viewpoint (the real planner is ``culvert_vision.planning``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.rig import Rig
from culvert_vision.planning.types import PlanResult, Stop, ViewpointResult


def simple_plan(
    rois: Sequence[Any],
    circle: CulvertCircle,
    robot_x_m: float,
    rig: Rig,
    *,
    reverse_tolerance_m: float = 0.2,
    infeasible: Sequence[str] = (),
) -> PlanResult:
    """Aim camera-2's axis at each ROI's centre from the nearest x that keeps pan and tilt
    inside 90 % of the limits. Infeasible when that x is behind the robot beyond the reverse
    tolerance (or the id is listed in ``infeasible``). One stop per ROI."""
    out, stops = [], []
    pan_max = 0.9 * min(abs(v) for v in rig.pan_limits_rad)
    tilt_max = 0.9 * min(abs(v) for v in rig.tilt_limits_rad)
    for r in rois:
        c = np.asarray(r.points_S, dtype=np.float64).mean(axis=0)
        dy, dz = c[1], c[2]
        dx = max(0.3, abs(dy) / math.tan(pan_max), abs(dz) / math.tan(tilt_max))
        x = float(c[0] - dx)
        pan = math.atan2(dy, dx)
        tilt = math.atan2(-dz, math.hypot(dx, dy))
        reason = None
        if r.id in infeasible:
            reason = "scripted infeasible"
        elif x < robot_x_m - reverse_tolerance_m:
            reason = f"needs x = {x:.2f} m, behind the robot at {robot_x_m:.2f} m"
        ok = reason is None
        out.append(
            ViewpointResult(
                r.id,
                ok,
                reason,
                pan,
                tilt,
                x,
                abs(pan) + abs(tilt),
                {"range": float(math.hypot(dx, math.hypot(dy, dz)))},
            )
        )
        if ok:
            stops.append(Stop(x, pan, tilt, (r.id,)))
    stops.sort(key=lambda s: s.x_m)
    return PlanResult(out, stops, {"planner": "tests' simple planner"})
