"""An in-process robot flown as the ROS 2 devices fly: those neither start a slew and return
nor walk through a frame (issue 26's optional ``AimsAhead`` / ``WalksThrough``), so an
in-process reference that should agree with a ROS 2 mission to the microsecond hides them."""

from __future__ import annotations

from typing import Any


class Without:
    """A device with one optional capability hidden (the protocols check for the method)."""

    def __init__(self, device: Any, hidden: str) -> None:
        self._device, self._hidden = device, hidden

    def __getattr__(self, name: str) -> Any:
        if name == self._hidden:
            raise AttributeError(name)
        return getattr(self._device, name)


def fly_like_ros_devices(runner: Any) -> Any:
    """``runner`` with its robot's aim-ahead and walk-through hidden; returns it."""
    runner.robot.base = Without(runner.robot.base, "walk_through")
    runner.robot.pan_tilt = Without(runner.robot.pan_tilt, "aim")
    return runner
