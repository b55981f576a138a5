"""Findings in the culvert owner's terms: a closed defect vocabulary mapped to AASHTO MBEI
elements/defects and NASSCO PACP codes, measurement from calibrated close-ups (crack width with
its resolution limit, length, area, orientation, extent), condition states with quantities per
element, PACP grades and quick ratings, suggested NBI and NYSDOT ratings (marked as
suggestions), and exports (PACP-style CSV columns, the element/state table, GeoJSON).

The core (``config``, ``vocabulary``, ``wallmap``, ``segment``, ``measure``, ``states``,
``coding``) is pure numpy/SciPy; ``run`` reads a run folder, ``export`` and ``report_html``
write files and report fragments, ``evaluate`` scores against the simulator's truth. Thresholds
and codes live in ``configs/condition/`` with their sources named."""

from culvert_vision.condition.coding import CodedFinding, CulvertSummary, code_finding, summarise
from culvert_vision.condition.config import (
    DEFAULT_CONDITION_CONFIG,
    ConditionConfig,
    load_condition_config,
)
from culvert_vision.condition.measure import Measurement, View, measure_window
from culvert_vision.condition.run import ConditionReport, CulvertDescription, assess_run

__all__ = [
    "DEFAULT_CONDITION_CONFIG",
    "CodedFinding",
    "ConditionConfig",
    "ConditionReport",
    "CulvertDescription",
    "CulvertSummary",
    "Measurement",
    "View",
    "assess_run",
    "code_finding",
    "load_condition_config",
    "measure_window",
    "summarise",
]
