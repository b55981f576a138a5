"""Shared fixtures of the planner tests: the default rig, the paper's 1.2 m culvert with the
gimbal 0.1 m above its axis, and ROI patches on its wall."""

from __future__ import annotations

import pytest

from culvert_vision.config import load_rig
from culvert_vision.geometry import CulvertCircle, Rig
from culvert_vision.planning import PlannerConfig


@pytest.fixture(scope="session")
def rig() -> Rig:
    return load_rig()


@pytest.fixture(scope="session")
def circle() -> CulvertCircle:
    return CulvertCircle(0.6, 0.0, -0.1)


@pytest.fixture(scope="session")
def cfg() -> PlannerConfig:
    return PlannerConfig()
