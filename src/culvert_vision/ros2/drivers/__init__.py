"""Clients of the vendors' ROS 2 drivers, as the drivers are, implementing the device protocols
of :mod:`culvert_vision.mission.hardware` (one module per driver):

* :mod:`.zed` camera-1 from ``zed-ros2-wrapper`` (colour + registered depth streams);
* :mod:`.spinnaker` camera-2 from ``spinnaker_camera_driver`` (software trigger by parameters);
* :mod:`.jtc` the pan-tilt behind a ros2_control ``joint_trajectory_controller``;
* :mod:`.spot_ros2` the base through ``spot_ros2`` (claim, power on, stand, ``trajectory``).

Their options (every name: namespaces, topics, actions, joints, frames) come from a robot
profile (:mod:`.profile`, ``configs/robots/*.yaml``); nothing is named in code.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import Robot


def make_driver_robot(
    node: Any,
    rig: Rig,
    profile: Any,
    *,
    sim_time: bool,
    warn: Callable[[str, str], None] | None = None,
    state_dir: Path | None = None,
) -> Robot:
    """A :class:`Robot` whose devices are clients of the drivers that ``profile`` names,
    over ``node``. ``warn(device, message)`` receives the devices' warnings (the mission
    journal); ``state_dir`` (the run folder) keeps what a resume needs (the culvert frame)."""
    from culvert_vision.ros2.drivers.common import DriverContext, GraphClock, NoLights
    from culvert_vision.ros2.drivers.jtc import JtcPanTilt
    from culvert_vision.ros2.drivers.spinnaker import SpinnakerCamera2
    from culvert_vision.ros2.drivers.spot_ros2 import SpotRos2Base
    from culvert_vision.ros2.drivers.zed import ZedCamera1

    g = profile.ros2
    ctx = DriverContext(
        node=node,
        clock=GraphClock(node, sim_time=sim_time, timeout_s=g.discovery_timeout_s),
        warn=warn or (lambda _d, _m: None),
        discovery_timeout_s=g.discovery_timeout_s,
        match_settle_s=g.match_settle_s,
        state_dir=state_dir,
    )
    makers: dict[tuple[str, str], Callable[[Any], Any]] = {
        ("base", "spot-ros2"): lambda c: SpotRos2Base(ctx, rig, c),
        ("pan_tilt", "jtc"): lambda c: JtcPanTilt(ctx, rig, c),
        ("camera1", "zed-ros2"): lambda c: ZedCamera1(ctx, rig, c),
        ("camera2", "spinnaker-ros2"): lambda c: SpinnakerCamera2(ctx, rig, c),
        ("lights", "none"): lambda _c: NoLights(),
    }
    dev = {role: makers[(role, e.backend)](e.config) for role, e in profile.devices.items()}
    ctx.pose_x = dev["base"].pose_x
    ctx.pan_tilt = dev["pan_tilt"].read
    return _DriverRobot(
        base=dev["base"],
        pan_tilt=dev["pan_tilt"],
        camera1=dev["camera1"],
        camera2=dev["camera2"],
        lights=dev["lights"],
        clock=ctx.clock,
    )


class _DriverRobot(Robot):
    """Connect the clock first (sim time needs /clock before anything is stamped)."""

    def connect(self) -> None:
        connect = getattr(self.clock, "connect", None)
        if connect is not None:
            connect()
        super().connect()
