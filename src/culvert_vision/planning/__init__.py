"""Viewpoint planning (paper III-C): dimensionless cost terms, a two-stage optimiser batched
over ROIs (grid search, then L-BFGS-B), self-occlusion keep-out and the visit schedule.

Pure numpy/SciPy: no I/O beyond :func:`load_planner_config`.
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
