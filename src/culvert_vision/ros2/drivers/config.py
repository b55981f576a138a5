"""The options of each vendor-driver backend, as a robot profile gives them
(``configs/robots/*.yaml``, one mapping per device). Every name the drivers use (namespaces,
topics, actions, services, parameters, joints, frames) is here, with the driver's default, so a
field team renames in the profile and never in code.

Pure data: parsing validates types and rejects unknown keys with the list of known ones (a
typo in a profile is an error that names it, not a silently ignored option).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from culvert_vision.errors import ConfigError

T = TypeVar("T")


class ProfileError(ConfigError):
    """A robot profile's device options are wrong; the message names the key and the fix."""


def join_name(namespace: str, name: str) -> str:
    """An absolute ROS name: ``name`` if absolute, else under ``namespace`` ('' or '/' is the
    root). ``join_name('/zed/zed_node', 'rgb/color/rect/image')`` is
    ``/zed/zed_node/rgb/color/rect/image``."""
    if name.startswith("/"):
        return name
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


def parse_options(cls: type[T], device: str, options: dict[str, Any]) -> T:
    """``cls(**options)`` with the profile's checks: unknown keys and wrong types are a
    :class:`ProfileError` naming the device and the key."""
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(options) - set(fields))
    if unknown:
        raise ProfileError(
            f"{device}: unknown option(s) {unknown} for this backend; known: {sorted(fields)}"
        )
    kw: dict[str, Any] = {}
    for k, v in options.items():
        default = getattr(cls, k, None) if not callable(getattr(cls, k, None)) else None
        kw[k] = _coerce(device, k, v, default)
    try:
        obj = cls(**kw)
    except (TypeError, ValueError) as exc:
        raise ProfileError(f"{device}: {exc}") from None
    check = getattr(obj, "check", None)
    if check is not None:
        try:
            check()
        except ValueError as exc:
            raise ProfileError(f"{device}: {exc}") from None
    return obj


def _coerce(device: str, key: str, v: Any, default: Any) -> Any:
    if v is None or default is None:
        return v
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise ProfileError(f"{device}.{key} must be true or false, got {v!r}")
        return v
    if isinstance(default, int | float) and not isinstance(default, bool):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ProfileError(f"{device}.{key} must be a number, got {v!r}")
        return type(default)(v) if isinstance(default, float) else v
    if isinstance(default, str) and not isinstance(v, str):
        raise ProfileError(f"{device}.{key} must be a string, got {v!r}")
    if isinstance(default, tuple):
        if not isinstance(v, list | tuple):
            raise ProfileError(f"{device}.{key} must be a list, got {v!r}")
        return tuple(v)
    return v


def _positive(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if v is not None and not v > 0:
            raise ValueError(f"{n} must be > 0, got {v}")


#: The ZED wrapper's topic names (relative to its node) before and from 5.1 (its CHANGELOG).
ZED_NAMES: dict[str, dict[str, str]] = {
    "5.1": {
        "image": "rgb/color/rect/image",
        "camera_info": "rgb/color/rect/camera_info",
        "depth": "depth/depth_registered",
        "depth_info": "depth/camera_info",
    },
    "4.x": {
        "image": "rgb/image_rect_color",
        "camera_info": "rgb/camera_info",
        "depth": "depth/depth_registered",
        "depth_info": "depth/camera_info",
    },
}


@dataclass(frozen=True)
class ZedConfig:
    """Camera-1 from ``stereolabs/zed-ros2-wrapper``: rectified left colour and registered
    depth, matched by stamp, from the node (``/<camera_name>/zed_node``)."""

    node: str = "/zed/zed_node"
    names: str = "5.1"  # the wrapper's naming: "5.1" (>= 5.1) or "4.x" (before 5.1)
    image: str | None = None  # None: the naming's default (relative to node, or absolute)
    camera_info: str | None = None
    depth: str | None = None
    depth_info: str | None = None
    frame_id: str = "zed_left_camera_frame_optical"  # our simulator's, when it serves this
    reliability: Literal["best_effort", "reliable"] = "reliable"  # the wrapper's default QoS
    stale_after_s: float = 3.0  # wall seconds without a new image: the stream is stale
    pair_timeout_s: float = 5.0  # wall seconds to wait for a colour+depth pair after settle
    intrinsics_tolerance: float = 0.01  # relative; over it: a journal warning
    depth_encoding: str | None = None  # None: accept 32FC1 or 16UC1 as published
    openni_depth_mode_param: str = "depth.openni_depth_mode"  # what the simulator serves

    def check(self) -> None:
        if self.names not in ZED_NAMES:
            raise ValueError(f"names must be one of {sorted(ZED_NAMES)}, got {self.names!r}")
        if self.reliability not in ("best_effort", "reliable"):
            raise ValueError(
                f"reliability must be best_effort or reliable, not {self.reliability!r}"
            )
        _positive(self, "stale_after_s", "pair_timeout_s", "intrinsics_tolerance")

    def topic(self, what: str) -> str:
        """Absolute topic name of ``image``, ``camera_info``, ``depth`` or ``depth_info``."""
        name = getattr(self, what) or ZED_NAMES[self.names][what]
        return join_name(self.node, name)

    def topics(self) -> list[str]:
        return [self.topic(w) for w in ("image", "camera_info", "depth", "depth_info")]


@dataclass(frozen=True)
class SpinnakerConfig:
    """Camera-2 from ``ros-drivers/flir_camera_driver`` (``spinnaker_camera_driver``): images on
    ``~/image_raw``, settings as the node's parameters (names of its parameter file)."""

    node: str = "/flir_camera"
    image: str = "image_raw"
    camera_info: str = "camera_info"
    frame_id: str = "flir_camera_optical"  # our simulator's, when it serves this
    trigger: Literal["software", "none"] = "software"  # none: the first frame after settle
    trigger_mode_param: str = "trigger_mode"
    trigger_source_param: str = "trigger_source"
    trigger_software_param: str = "trigger_software"
    trigger_timeout_s: float = 5.0  # wall seconds for a fired frame to arrive
    frame_timeout_s: float = 5.0  # wall seconds for a streamed frame (trigger: none)
    exposure_us: float | None = None  # set with exposure_auto Off, else the camera's auto
    gain_db: float | None = None
    exposure_auto_param: str = "exposure_auto"
    exposure_param: str = "exposure_time"
    gain_auto_param: str = "gain_auto"
    gain_param: str = "gain"
    # reliable: a triggered close-up is never lost to best effort (image_transport publishes
    # reliable); pre-flight refuses best effort for large triggered frames
    reliability: Literal["best_effort", "reliable"] = "reliable"
    intrinsics_tolerance: float = 0.01

    def check(self) -> None:
        if self.trigger not in ("software", "none"):
            raise ValueError(f"trigger must be software or none, got {self.trigger!r}")
        if self.reliability not in ("best_effort", "reliable"):
            raise ValueError(
                f"reliability must be best_effort or reliable, not {self.reliability!r}"
            )
        _positive(self, "trigger_timeout_s", "frame_timeout_s", "exposure_us")

    def topic(self, what: str) -> str:
        return join_name(self.node, getattr(self, what))

    def topics(self) -> list[str]:
        return [self.topic("image"), self.topic("camera_info")]


@dataclass(frozen=True)
class JtcConfig:
    """The pan-tilt behind a ros2_control ``joint_trajectory_controller``."""

    action: str = "/gimbal_trajectory_controller/follow_joint_trajectory"
    joint_states: str = "/joint_states"
    joints: tuple[str, str] = ("gimbal_pan_joint", "gimbal_tilt_joint")  # (pan, tilt)
    min_duration_s: float = 0.2  # time_from_start of the shortest goal
    goal_time_tolerance_s: float = 1.0  # sent with every goal
    goal_tolerance_rad: float | None = None  # None: the controller's configured default
    reached_tolerance_rad: float = 0.01  # joint_states this close to the target: reached
    timeout_s: float = 10.0  # wall seconds beyond the trajectory's duration
    # the controller's ROS 2 distribution: its control_msgs generation (humble and jazzy
    # speak 4.x/5.x, the same FollowJointTrajectory; kilted and rolling 6.x, which differs)
    control_msgs: Literal["humble", "jazzy", "kilted"] = "jazzy"

    def check(self) -> None:
        if self.control_msgs not in ("humble", "jazzy", "kilted"):
            raise ValueError(
                f"control_msgs must be humble, jazzy or kilted (the controller's ROS 2 "
                f"distribution; rolling speaks kilted's), got {self.control_msgs!r}"
            )
        if len(self.joints) != 2 or not all(isinstance(j, str) and j for j in self.joints):
            raise ValueError(f"joints must be [pan_joint, tilt_joint], got {list(self.joints)}")
        _positive(self, "min_duration_s", "reached_tolerance_rad", "timeout_s")


@dataclass(frozen=True)
class PtuConfig:
    """The pan-tilt on a FLIR PTU through ``flir_ptu_driver`` (node ``/ptu/ptu_driver``):
    commands on ``cmd``, angles on ``state`` remapped to ``/joint_states``."""

    cmd: str = "/ptu/cmd"
    joint_states: str = "/joint_states"
    joints: tuple[str, str] = ("ptu_pan", "ptu_tilt")  # <joint_name_prefix>pan, ...tilt
    velocity_rad_s: float | None = None  # None: the rig's slew rate
    reached_tolerance_rad: float = 0.01  # at rest this close to the target: reached
    settle_s: float = 0.5  # robot seconds past the swing's time before "short of it" counts
    timeout_s: float = 10.0  # wall seconds beyond the swing's time

    def check(self) -> None:
        if len(self.joints) != 2 or not all(isinstance(j, str) and j for j in self.joints):
            raise ValueError(f"joints must be [pan_joint, tilt_joint], got {list(self.joints)}")
        _positive(self, "velocity_rad_s", "reached_tolerance_rad", "timeout_s")

    def topics(self) -> list[str]:
        return [self.cmd, self.joint_states]


@dataclass(frozen=True)
class SpotRos2Config:
    """The base through ``bdaiinstitute/spot_ros2``: ``std_srvs/Trigger`` services, the
    ``trajectory`` action (``spot_msgs/action/Trajectory`` in ``body``) and ``odometry``, all
    under ``/<spot_name>/`` when a name is set."""

    spot_name: str = ""
    claim: str = "claim"
    power_on: str = "power_on"
    stand: str = "stand"
    stop: str = "stop"
    trajectory: str = "trajectory"
    odometry: str = "odometry"
    body_frame: str = "body"  # spot_ros2 aborts any other frame_id
    culvert_odometry: str = "/culvert/odom"  # odometry republished into the culvert frame
    culvert_frame: str = "culvert"
    start_x_m: float = 0.0  # the culvert x of the robot where the mission starts
    speed_m_s: float | None = None  # None: the rig's base speed
    turn_rate_rad_s: float = 0.5
    duration_margin_s: float = 3.0  # added to distance / speed (and rounded up: the driver
    # reads whole seconds of the duration)
    precise_positioning: bool = True
    position_tolerance_m: float = 0.03
    lateral_tolerance_m: float = 0.05
    heading_tolerance_rad: float = 0.035
    max_goals: int = 3  # per move: the walk, then corrections from odometry
    stall_s: float = 4.0  # robot seconds of a goal without odometry moving: stop, fault
    stall_m: float = 0.02
    stale_after_s: float = 3.0  # wall seconds without odometry: the driver is gone
    service_timeout_s: float = 15.0  # claim, power_on and stand can take seconds each
    settle_s: float = 0.0  # robot seconds to wait after a move before it counts as settled
    max_clock_skew_s: float = 60.0  # odometry stamped this far from our clock: a fault

    def check(self) -> None:
        _positive(self, "speed_m_s", "turn_rate_rad_s", "stall_s", "stale_after_s")
        _positive(self, "position_tolerance_m", "lateral_tolerance_m", "heading_tolerance_rad")
        if self.max_goals < 1:
            raise ValueError(f"max_goals must be >= 1, got {self.max_goals}")

    def name(self, what: str) -> str:
        """Absolute name of a service, the action or the odometry topic."""
        return join_name(self.spot_name, getattr(self, what))

    def topics(self) -> list[str]:
        return [self.name("odometry"), self.culvert_odometry]


@dataclass(frozen=True)
class GraphConfig:
    """How the mission's node joins the drivers' graph: the profile's optional ``graph:``
    block (the defaults suit a robot's own computer; the profile names the clock:
    ``clock: ros2`` or ``wall``)."""

    clock_probe_s: float = 10.0  # wall seconds to look for a /clock publisher (clock: ros2)
    discovery_timeout_s: float = 20.0  # wall seconds for each driver to appear
    match_settle_s: float = 0.5  # after discovering a server, before the first request

    def check(self) -> None:
        _positive(self, "clock_probe_s", "discovery_timeout_s")
