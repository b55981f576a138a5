"""Lights the mission does not switch (``lights: {backend: none}``): the robot's own are on,
or it has none. No ROS, no I/O."""

from __future__ import annotations

from culvert_vision.mission.hardware import FlagDevice


class NoLights(FlagDevice):
    """The calls are accepted and change nothing."""

    def set_flood(self, on: bool) -> None:
        pass

    def set_inspection(self, on: bool, level: float = 1.0) -> None:
        if not 0.0 <= level <= 1.0:
            raise ValueError(f"inspection light level must be in [0, 1], got {level}")

    def all_off(self) -> None:
        pass
