"""The physical floor of a mission's field time (pure: no clock, no I/O).

Field time runs portal to portal: from the start at the entrance until the robot is out at its
exit portal. Its floor is what no schedule can beat with the same work: walking the shortest
route from the start that reaches every place the mission took a frame or a close-up and ends
at the exit, at the base's speed, plus the settle pause of every close-up stop. Frames, slews,
the gait's starts and stops and every wait for an answer are above the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

from culvert_vision.mission.controller import MissionState


@dataclass(frozen=True)
class FieldFloor:
    """The floor of one mission: ``walk_m`` of route, ``stops`` close-up stops."""

    walk_m: float
    stops: int
    speed_m_s: float
    settle_s: float

    @property
    def floor_s(self) -> float:
        return self.walk_m / self.speed_m_s + self.stops * self.settle_s


def route_m(start_x_m: float, xs: list[float], exit_x_m: float | None) -> float:
    """Length of the shortest walk along the axis from ``start_x_m`` through every x in ``xs``
    ending at ``exit_x_m`` (anywhere when None): the interval's length plus the cheaper of
    the two ways round it."""
    lo = min([start_x_m, *xs])
    hi = max([start_x_m, *xs])
    if exit_x_m is None:
        return (hi - lo) + min(start_x_m - lo, hi - start_x_m)
    lo, hi = min(lo, exit_x_m), max(hi, exit_x_m)
    return (hi - lo) + min(
        (start_x_m - lo) + (hi - exit_x_m),  # down to lo first, then up and back to the exit
        (hi - start_x_m) + (exit_x_m - lo),  # up to hi first
    )


def field_floor(
    state: MissionState, speed_m_s: float, settle_s: float, start_x_m: float = 0.0
) -> FieldFloor:
    """The floor of the mission ``state`` flew: its frames and close-ups, its exit portal (the
    entrance after a return on a low battery; where the last work ended without an exit)."""
    if not speed_m_s > 0:
        raise ValueError(f"speed_m_s must be > 0, got {speed_m_s}")
    xs = [f.x_m for f in state.frames.values()] + [c.x_m for c in state.captures.values()]
    exit_x = 0.0 if state.abort_reason == "battery" else state.config.exit_x_m
    return FieldFloor(route_m(start_x_m, xs, exit_x), len(state.captures), speed_m_s, settle_s)
