"""Shared fixtures of the simulator tests: small cameras keep every render fast."""

from __future__ import annotations

from dataclasses import replace

import pytest

from culvert_vision.config import load_rig
from culvert_vision.geometry.rig import Rig
from culvert_vision.sim import Scene, load_scene


@pytest.fixture(scope="session")
def small_rig() -> Rig:
    rig = load_rig()
    return replace(rig, camera1=rig.camera1.scaled(320, 180), camera2=rig.camera2.scaled(306, 256))


@pytest.fixture(scope="session")
def smoke() -> Scene:
    return load_scene("smoke")


@pytest.fixture(scope="session")
def culvert110() -> Scene:
    return load_scene("culvert-110")
