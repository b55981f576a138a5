"""Planar frames of a Spot in a culvert: the robot's ``odom`` frame and the culvert frame S.

Spot's odometry gives the body's planar pose in ``odom`` (a frame fixed where the robot booted).
The mission lives in the culvert frame S (+x_S along the culvert, +y_S to the left). The anchor
``T_odom_S`` (the pose of S in odom) is fixed once per mission, where the operator set the
robot down facing along the culvert: the body's pose then is (x_S = start, y_S = 0, heading 0).
Names carry direction: ``T_odom_body`` maps body coordinates into odom.

Pure planar geometry, no SDK: the backend converts to and from bosdyn's protos at its rim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SE2:
    """A planar rigid transform: rotation by ``yaw`` (rad) then translation (``x``, ``y``) m."""

    x: float
    y: float
    yaw: float

    def __mul__(self, other: SE2) -> SE2:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return SE2(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.yaw + other.yaw),
        )

    def inverse(self) -> SE2:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return SE2(-(c * self.x + s * self.y), s * self.x - c * self.y, wrap_angle(-self.yaw))

    def as_dict(self) -> dict[str, float]:
        return {"x": self.x, "y": self.y, "yaw": self.yaw}

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> SE2:
        try:
            vals = [float(d[k]) for k in ("x", "y", "yaw")]
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"an SE2 pose needs numbers x, y and yaw, got {d!r}") from exc
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"an SE2 pose must be finite, got {d!r}")
        return cls(*vals)


def wrap_angle(a: float) -> float:
    """``a`` wrapped into [-pi, pi]."""
    return math.remainder(float(a), 2.0 * math.pi)


def anchor_from_body(T_odom_body: SE2, x_S_m: float = 0.0) -> SE2:
    """The culvert frame's pose in odom (``T_odom_S``) that puts the body at (``x_S_m``, 0)
    with heading 0 in S: the body's heading is the culvert axis."""
    return T_odom_body * SE2(-float(x_S_m), 0.0, 0.0)


def body_in_culvert(T_odom_S: SE2, T_odom_body: SE2) -> SE2:
    """The body's pose in S (``T_S_body``): x_S along the axis, y_S the lateral offset, yaw the
    heading error."""
    return T_odom_S.inverse() * T_odom_body


def axis_goal_in_odom(T_odom_S: SE2, x_S_m: float) -> SE2:
    """Where the body should be, in odom, to stand on the culvert axis at ``x_S_m`` facing
    along it (lateral offset and heading corrected)."""
    return T_odom_S * SE2(float(x_S_m), 0.0, 0.0)
