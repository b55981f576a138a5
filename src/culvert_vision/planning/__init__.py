"""Viewpoint planning (paper III-C): dimensionless cost terms, a two-stage optimiser batched
over ROIs (grid search, then L-BFGS-B), self-occlusion keep-out and the visit schedule.

    from culvert_vision.config import load_rig
    from culvert_vision.planning import RoiTarget, plan_viewpoints

    plan = plan_viewpoints([RoiTarget("W01-R1", fused.outline_S)], fit.circle, x_now, load_rig())
    for stop in plan.schedule:        # ascending x; one stop may serve several ROIs
        move_to(stop.x_m); point(stop.pan_rad, stop.tilt_rad); capture(stop.roi_ids)
    plan.by_id("W01-R1").feasible     # False with .reason ("out of reach: ...") if no pose works

Pure numpy/SciPy: no I/O beyond :func:`load_planner_config`. ``culvert-vision plan`` is the
same from the command line (``culvert_vision.cli.plan``); ``planning.reference`` holds the
dense brute force and the per-pose loop the tests and ``benchmarks/viewpoint.py`` compare with.
"""

from culvert_vision.planning.config import PlannerConfig, default_planner_path, load_planner_config
from culvert_vision.planning.optimizer import plan_viewpoints, travel_window
from culvert_vision.planning.types import (
    REASON_CODES,
    PlanResult,
    RoiTarget,
    Stop,
    ViewpointResult,
)

__all__ = [
    "REASON_CODES",
    "PlanResult",
    "PlannerConfig",
    "RoiTarget",
    "Stop",
    "ViewpointResult",
    "default_planner_path",
    "load_planner_config",
    "plan_viewpoints",
    "travel_window",
]
