"""Conversions between culvert-vision data and ROS 2 messages.

Images travel bit-exact (rgb8, 32FC1, 16SC1, ...), intrinsics as CameraInfo, times as
``builtin_interfaces/Time`` (nanoseconds), poses along the culvert axis as Odometry.
"""

from __future__ import annotations

import base64
import json
import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from numpy.typing import NDArray
from sensor_msgs.msg import CameraInfo, Image, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.ros2.drivers.images import RAW_ENCODINGS, raw_array

#: encoding -> (numpy dtype, channels): one table for the bridge and the drivers' clients
ENCODINGS = RAW_ENCODINGS


def to_time(t_s: float) -> Time:
    """Seconds to ``builtin_interfaces/Time`` (rounded to the nanosecond)."""
    if not (math.isfinite(t_s) and t_s >= 0):
        raise ValueError(f"a ROS time must be a finite number of seconds >= 0, got {t_s}")
    ns = round(t_s * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_time(t: Time) -> float:
    return t.sec + t.nanosec * 1e-9


def time_key(t: Time) -> int:
    """A time as integer nanoseconds: the key that matches messages of one capture."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def image_msg(array: NDArray[Any], encoding: str, stamp: Time, frame_id: str) -> Image:
    """An (H, W) or (H, W, C) array as a sensor_msgs/Image of ``encoding``."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unsupported encoding {encoding!r}; use one of {sorted(ENCODINGS)}")
    dtype, channels = ENCODINGS[encoding]
    a = np.ascontiguousarray(array)
    shape_ok = (a.ndim == 2 and channels == 1) or (a.ndim == 3 and a.shape[2] == channels)
    if a.dtype != dtype or not shape_ok:
        want = "(H, W)" if channels == 1 else f"(H, W, {channels})"
        raise ValueError(
            f"{encoding} needs a {dtype} array of shape {want}, got {a.dtype} {a.shape}"
        )
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(a.shape[1] * channels * dtype.itemsize)
    msg.data = a.tobytes()
    return msg


def image_array(msg: Image) -> NDArray[Any]:
    """A sensor_msgs/Image as a numpy array (a copy), shape (H, W) or (H, W, C)."""
    return raw_array(
        bytes(msg.data), msg.width, msg.height, msg.step, msg.encoding, bool(msg.is_bigendian)
    )


def camera_info_msg(camera: PinholeCamera, stamp: Time, frame_id: str) -> CameraInfo:
    """Intrinsics of an undistorted pinhole camera as sensor_msgs/CameraInfo."""
    msg = CameraInfo()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.width, msg.height = camera.width, camera.height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [camera.fx, 0.0, camera.cx, 0.0, 0.0, camera.fy, camera.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def camera_from_info(msg: CameraInfo) -> PinholeCamera:
    k = list(msg.k)
    if any(abs(d) > 1e-12 for d in msg.d):
        raise ValueError(
            "camera_info has lens distortion; culvert-vision needs rectified images "
            "(subscribe to the driver's image_rect topics)"
        )
    return PinholeCamera(int(msg.width), int(msg.height), k[0], k[4], k[2], k[5])


def odometry_msg(x_m: float, stamp: Time, frame_id: str, child_frame_id: str) -> Odometry:
    """A pose at ``x_m`` along the frame's +x axis, identity orientation."""
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(x_m)
    msg.pose.pose.orientation.w = 1.0
    return msg


def ccf_x_from_odometry(msg: Odometry, origin_x_m: float = 0.0, yaw_rad: float = 0.0) -> float:
    """Axial position in the culvert frame from odometry in the robot's odom frame.

    The culvert axis is the odom frame's direction ``yaw_rad`` through ``origin_x_m`` on its
    x axis (the gimbal centre at mission start); the position is projected onto it.
    """
    p = msg.pose.pose.position
    return (p.x - origin_x_m) * math.cos(yaw_rad) + p.y * math.sin(yaw_rad)


def joint_state_msg(
    names: tuple[str, str], pan_rad: float, tilt_rad: float, stamp: Time
) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(pan_rad), float(tilt_rad)]
    return msg


def pan_tilt_from_joint_state(msg: JointState, names: tuple[str, str]) -> tuple[float, float]:
    pos = dict(zip(msg.name, msg.position, strict=False))
    missing = [n for n in names if n not in pos]
    if missing:
        raise ValueError(f"joint_states lacks {missing}; it has {list(msg.name)}")
    return float(pos[names[0]]), float(pos[names[1]])


def trajectory_msg(
    names: tuple[str, str], pan_rad: float, tilt_rad: float, duration_s: float, stamp: Time
) -> JointTrajectory:
    """A one-point trajectory to (pan, tilt), reached ``duration_s`` after start."""
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.joint_names = list(names)
    pt = JointTrajectoryPoint()
    pt.positions = [float(pan_rad), float(tilt_rad)]
    ns = max(0, round(duration_s * 1e9))
    pt.time_from_start.sec, pt.time_from_start.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    msg.points = [pt]
    return msg


def pan_tilt_from_trajectory(msg: JointTrajectory, names: tuple[str, str]) -> tuple[float, float]:
    """The final point's (pan, tilt) of a trajectory on the gimbal's two joints."""
    if not msg.points:
        raise ValueError("the gimbal trajectory has no points")
    pos = dict(zip(msg.joint_names, msg.points[-1].positions, strict=False))
    missing = [n for n in names if n not in pos]
    if missing:
        raise ValueError(
            f"the gimbal trajectory lacks joints {missing}; it names {list(msg.joint_names)}"
        )
    return float(pos[names[0]]), float(pos[names[1]])


# -- simulator ground truth as JSON (arrays base64, exact) ----------------------------------------


def _encode(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        a = np.ascontiguousarray(v)
        return {
            "__ndarray__": base64.b64encode(a.tobytes()).decode("ascii"),
            "dtype": a.dtype.str,
            "shape": list(a.shape),
        }
    if isinstance(v, dict):
        return {str(k): _encode(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_encode(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def _decode(v: Any) -> Any:
    if isinstance(v, dict):
        if "__ndarray__" in v:
            raw = base64.b64decode(v["__ndarray__"])
            return np.frombuffer(raw, dtype=np.dtype(v["dtype"])).reshape(v["shape"]).copy()
        return {k: _decode(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_decode(x) for x in v]
    return v


def truth_json(truth: dict[str, Any], stamp: Time) -> str:
    """Simulator ground truth of one capture as JSON, keyed to the capture's stamp."""
    return json.dumps({"stamp_ns": time_key(stamp), "truth": _encode(truth)})


def truth_from_json(text: str) -> tuple[int, dict[str, Any]]:
    """(stamp in ns, truth dict) from :func:`truth_json`."""
    d = json.loads(text)
    return int(d["stamp_ns"]), _decode(d["truth"])
