"""Planar geometry of the base's moves (pure; no ROS): poses in the odom, culvert and body
frames, the goal that takes the robot back onto the culvert axis, and a goal's duration.

Frames: odom (the driver's odometry), S (the culvert frame: x along the axis, anchored at the
robot's pose at the start of the mission), B (the robot's body, where spot_ros2 wants goals).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Pose2:
    """A planar pose: position (m) and heading (rad)."""

    x: float
    y: float
    yaw: float


def yaw_of(q: Any) -> float:
    """Heading (rad) of a quaternion (x, y, z, w) about z."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def wrap(a: float) -> float:
    """An angle in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def pose_of(msg: Any) -> Pose2:
    """The planar pose of a ``nav_msgs/Odometry`` (any object with ``pose.pose``)."""
    p = msg.pose.pose
    return Pose2(float(p.position.x), float(p.position.y), yaw_of(p.orientation))


def to_culvert(p_odom: Pose2, anchor: Pose2, start_x_m: float) -> Pose2:
    """A pose in the odom frame expressed in the culvert frame anchored at ``anchor``."""
    c, s = math.cos(anchor.yaw), math.sin(anchor.yaw)
    dx, dy = p_odom.x - anchor.x, p_odom.y - anchor.y
    return Pose2(start_x_m + c * dx + s * dy, -s * dx + c * dy, wrap(p_odom.yaw - anchor.yaw))


def reanchor(p_odom: Pose2, p_S: Pose2, start_x_m: float) -> Pose2:
    """The anchor under which ``p_odom`` is ``p_S`` in the culvert frame (the inverse of
    :func:`to_culvert` for the anchor): after the driver's odometry began again at a new
    origin, the robot's pose before the jump keeps its culvert position."""
    yaw = wrap(p_odom.yaw - p_S.yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    u, v = p_S.x - start_x_m, p_S.y
    return Pose2(p_odom.x - (c * u - s * v), p_odom.y - (s * u + c * v), yaw)


def body_goal(current_S: Pose2, x_target: float) -> Pose2:
    """The goal, in the body frame, that takes the robot from ``current_S`` to the culvert
    axis at ``x_target`` facing along +x_S (pure; the correction of drift and heading)."""
    ex, ey = x_target - current_S.x, -current_S.y
    c, s = math.cos(current_S.yaw), math.sin(current_S.yaw)
    return Pose2(c * ex + s * ey, -s * ex + c * ey, wrap(-current_S.yaw))


def goal_duration_s(
    goal_B: Pose2, speed_m_s: float, turn_rate_rad_s: float, margin_s: float
) -> int:
    """Whole seconds for a goal (the driver reads ``duration.sec`` only): the time to walk the
    distance and turn the heading at the given rates, plus a margin, rounded up, at least 1."""
    walk = math.hypot(goal_B.x, goal_B.y) / speed_m_s
    turn = abs(goal_B.yaw) / turn_rate_rad_s
    return max(1, math.ceil(max(walk, turn) + margin_s))
